"""Where ``surg-envs benchmark`` trains its (env, algo, seed) runs: in this process one after the other
(``--executor local``, the default) or as Ray tasks (``--executor ray [--address ADDR]``).

Both executors run the same function on the same :class:`RunJob` and return the same run record, so
``results.json``/``results.md`` have the same form whichever ran them. Each finished run's record is written at
once to ``<run_dir>/benchmark_run.json`` (by the driver); a re-run of the benchmark with the same output
directory skips every run whose record is there for the same env, algorithm, seed, budget and evaluation
episodes.

Ray (``pip install 'surg-envs[cluster]'``):

* no ``--address``: a local Ray is started on this machine (one task per CPU; each task trains with one torch
  thread) and shut down at the end;
* ``--address ADDR``: an existing cluster (``ray start --head`` on the head node prints it, e.g.
  ``10.0.0.5:6379``; ``auto`` finds a cluster started on this machine; ``ray://HOST:10001`` goes through Ray
  Client). surg-envs must be installed on every node, and ``--out`` must be on a filesystem every node sees (the
  runs' model files are written where their task runs; the result records come back to the driver);
* a task whose worker dies (killed, out of memory, node lost) is retried up to :data:`MAX_RETRIES` times by Ray;
  a run that raises an ordinary error is not retried and stops the benchmark with that error;
* an address that cannot be reached is a one-line error before anything runs.
"""

from __future__ import annotations

import json
import os
import socket
from dataclasses import asdict, dataclass

MAX_RETRIES = 3
RECORD = "benchmark_run.json"
EXECUTORS = ("local", "ray")


class ExecutorError(ValueError):
    pass


class _AlreadyUp(Exception):
    pass


@dataclass(frozen=True)
class RunJob:
    env_id: str
    algo: str
    seed: int
    steps: int
    run_dir: str
    episodes: int
    progress: bool = True
    overwrite: bool = False

    def key(self) -> dict:
        return {"env_id": self.env_id, "algo": self.algo, "seed": self.seed, "steps": self.steps,
                "episodes": self.episodes}


def finished_record(job: RunJob) -> dict | None:
    """The run record left by an earlier benchmark for exactly this job, or None."""
    path = os.path.join(job.run_dir, RECORD)
    try:
        with open(path) as fh:
            saved = json.load(fh)
    except (OSError, ValueError):
        return None
    return saved.get("run") if saved.get("job") == job.key() else None


def save_record(job: RunJob, run: dict) -> None:
    os.makedirs(job.run_dir, exist_ok=True)
    tmp = os.path.join(job.run_dir, RECORD + ".tmp")
    with open(tmp, "w") as fh:
        json.dump({"job": job.key(), "run": run}, fh)
    os.replace(tmp, os.path.join(job.run_dir, RECORD))


def execute(job: RunJob, log=None) -> dict:
    """Train and evaluate one benchmark run (``agents.benchmark.benchmark_run``); the run record."""
    from agents.benchmark import benchmark_run

    return benchmark_run(**asdict(job), log=log)


class LocalExecutor:
    """Runs each job when it is submitted, in this process."""

    def __init__(self, log):
        self.log = log

    def submit(self, job: RunJob, fn=execute):
        done = finished_record(job)
        if done is not None:
            self.log(f"[benchmark] {job.run_dir}: finished in an earlier benchmark, skipping")
            return done
        run = fn(job, self.log)
        save_record(job, run)
        return run

    def gather(self, handles: list) -> list[dict]:
        return list(handles)

    def close(self) -> None:
        pass


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    if address == "auto":
        return
    hostport = address.split("://", 1)[-1].rstrip("/")
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise ExecutorError(f"--address must be HOST:PORT, ray://HOST:PORT or auto, got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as e:
        raise ExecutorError(f"--address {address}: cannot reach a Ray cluster there ({e.strerror or e}); start one "
                            f"with 'ray start --head' or leave --address out for a local Ray") from None


class RayExecutor:
    """Submits each job as a Ray task (``max_retries`` :data:`MAX_RETRIES` for dead workers); :meth:`gather`
    collects them in the order they finish, writing each one's record as it arrives."""

    def __init__(self, log, address: str | None = None, num_cpus: int | None = None):
        try:
            import ray
        except ImportError:
            raise ExecutorError("--executor ray needs ray: pip install 'surg-envs[cluster]'") from None
        self.ray, self.log = ray, log
        if address:
            _check_reachable(address)
        import agents

        # local workers import this copy of the code (a checkout or the installed package)
        code_root = os.path.dirname(os.path.dirname(os.path.abspath(agents.__file__)))
        runtime_env = {"env_vars": {"PYTHONPATH": os.pathsep.join(
            p for p in (code_root, os.environ.get("PYTHONPATH")) if p)}} if not address else None
        kwargs = dict(address=address) if address else dict(num_cpus=num_cpus, object_store_memory=200 * 2**20,
                                                            include_dashboard=False)
        self._owner = not ray.is_initialized()  # reuse a Ray this process already joined (and leave it up)
        try:
            if not self._owner:
                raise _AlreadyUp
            ray.init(runtime_env=runtime_env, log_to_driver=True, configure_logging=False, **kwargs)
        except _AlreadyUp:
            pass
        except (ConnectionError, RuntimeError, ValueError) as e:
            raise ExecutorError(f"--executor ray: cannot start or join Ray{f' at {address}' if address else ''}: "
                                f"{str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
        self._task = ray.remote(num_cpus=1, max_retries=MAX_RETRIES, retry_exceptions=False)(_ray_task)
        res = ray.cluster_resources()
        log(f"[benchmark] Ray {ray.__version__}: {int(res.get('CPU', 0))} CPUs on "
            f"{len([n for n in ray.nodes() if n.get('Alive')])} node(s)"
            + (f" at {address}" if address else " (local)"))

    def submit(self, job: RunJob, fn=execute):
        done = finished_record(job)
        if done is not None:
            self.log(f"[benchmark] {job.run_dir}: finished in an earlier benchmark, skipping")
            return done
        self.log(f"[benchmark] {job.env_id}: submitted {job.algo} seed {job.seed} ({job.steps:,} steps) "
                 f"-> {job.run_dir}")
        return (job, self._task.remote(fn, job))

    def gather(self, handles: list) -> list[dict]:
        ray = self.ray
        out: list = list(handles)
        pending = {h[1]: i for i, h in enumerate(handles) if isinstance(h, tuple)}
        total = len(pending)
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            i = pending.pop(ready[0])
            job = handles[i][0]
            try:
                run = ray.get(ready[0])
            except ray.exceptions.RayTaskError as e:
                raise ExecutorError(f"{job.run_dir}: the run failed: {e.cause!r}") from None
            except ray.exceptions.WorkerCrashedError:
                raise ExecutorError(f"{job.run_dir}: the run's worker died {MAX_RETRIES + 1} times") from None
            save_record(job, run)
            out[i] = run
            self.log(f"[benchmark] finished {job.env_id} {job.algo} seed {job.seed} ({total - len(pending)}/"
                     f"{total} of this batch): {job.run_dir}")
        return out

    def close(self) -> None:
        if self._owner:
            self.ray.shutdown()


def _ray_task(fn, job: RunJob) -> dict:
    import torch

    torch.set_num_threads(1)
    return fn(job, lambda m: print(m, flush=True))


def make_executor(name: str, log, address: str | None = None):
    if name not in EXECUTORS:
        raise ExecutorError(f"--executor must be one of {', '.join(EXECUTORS)}, got {name!r}")
    if name == "local":
        if address:
            raise ExecutorError("--address is for --executor ray")
        return LocalExecutor(log)
    return RayExecutor(log, address)


def gather_all(executor, batches: list[list]) -> list[list[dict]]:
    """Gather several lists of handles at once (so every run's record is written as soon as it finishes, in
    whatever batch); the run records, list by list."""
    flat = executor.gather([h for b in batches for h in b])
    out, i = [], 0
    for b in batches:
        out.append(flat[i:i + len(b)])
        i += len(b)
    return out
