"""Reproductions of published figures: each sets up the paper's conditions and reports what the simulation does.

Each module has ``run_cli(episodes, seed, robustness, progress)``, ``write(result, out_dir)`` (figure, markdown
table, JSON) and ``markdown_table(result)``.
"""

REPRODUCTIONS = {
    "krupa-fig3": "surg_envs.app.reproductions.krupa_fig3",
    "krupa-fig7": "surg_envs.app.reproductions.krupa_fig7",
    "duindam-fig3": "surg_envs.app.reproductions.duindam_fig3",
    "duindam-fig4": "surg_envs.app.reproductions.duindam_fig4",
    "heart-comparison": "surg_envs.app.reproductions.heart_comparison",
    "cleaning-suction": "surg_envs.app.reproductions.cleaning_suction",
    "heart-recordings": "surg_envs.app.reproductions.heart_recordings",
}


class Progress:
    """Progress lines on stderr for a reproduction that runs one long job: what runs, how far, time left.

    ``update(done)`` prints ``[name] what: done/total unit, E s elapsed, ~L s left`` at most every
    ``every_s`` seconds of wall time (and always at ``done == total``); ``enabled=False`` prints nothing."""

    def __init__(self, name: str, what: str, total: float, unit: str = "", enabled: bool = True,
                 every_s: float = 2.0, stream=None):
        import sys
        import time

        self._clock = time.perf_counter
        self.name, self.what, self.total, self.unit = name, what, float(total), unit
        self.enabled, self.every_s = enabled, every_s
        self.stream = stream if stream is not None else sys.stderr
        self._start = self._clock()
        self._last = -float("inf")
        if enabled:
            print(f"[{name}] {what}: 0/{self.total:g}{unit} ...", file=self.stream, flush=True)

    def update(self, done: float) -> None:
        if not self.enabled:
            return
        now = self._clock()
        finished = done >= self.total - 1e-9
        if not finished and now - self._last < self.every_s:
            return
        self._last = now
        elapsed = now - self._start
        left = elapsed * (self.total - done) / done if done > 0 else float("nan")
        eta = "done" if finished else (f"~{left:.0f} s left" if left == left else "time left unknown")
        print(f"[{self.name}] {self.what}: {min(done, self.total):g}/{self.total:g}{self.unit}, "
              f"{elapsed:.0f} s elapsed, {eta}", file=self.stream, flush=True)
