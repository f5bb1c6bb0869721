"""A batch core with one live ``MjData`` per env, stepped by ``mj_step`` on a thread pool: for scenes whose
trajectory depends on the constraint solver's warm start, which ``mujoco.rollout`` does not return.

Why not :class:`~surg_envs.vector.batch_physics.BatchPhysics` everywhere: ``mujoco.rollout`` starts every call from
a state and an initial warm start and returns neither ``qacc`` nor ``qacc_warmstart``, so each control step's first
substep starts the solver from an estimate. Where the solve is exact from any start (the trocar arm's equality
constraints: Newton's one step on a quadratic) that costs nothing; where contacts are soft and the solver stops at
its tolerance after one iteration (VesselClamping's vessel lying on the organ: ``solver_niter = 1`` with a good warm
start), the solution carries the warm start's history: the estimate moves ``qacc`` of the vessel's hinges by ~1e-5
and the state by ~1e-8 a step, enough to flip float32 observations. With one ``MjData`` per env each env's solver
sees exactly the single env's warm-start chain, and after the step the data holds everything the single env's does
(contacts, constraint forces, site poses for ray casts), so the task's per-env MuJoCo queries run on it directly.

Same array interface as ``BatchPhysics`` (``state``, ``sensordata``, ``ctrl``, ``models``, ``load``, ``step``,
``time``, ``nthread``, ``close``), so :class:`~surg_envs.vector.batch_arm.BatchArm` and the benchmark's raw-physics
loop (``surg_envs/app/bench.py: native_vector_rates``) use it unchanged. MuJoCo's Python bindings release the GIL
inside ``mj_step``, so ``nthread`` Python threads step ``nthread`` envs at a time; the GIL-held Python per env (a few
array copies) is ~5 % of the physics. Memory: ~0.5 MB resident per env for the clamping scene.

Stability is the single env's test (``MujocoTaskEnv._step_physics``): no new MuJoCo warning (its NaN/huge-value
checks reset the state and count one) and finite activations.
"""

from __future__ import annotations

import copy
import math
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

from surg_envs.vector.batch_physics import FULL, StateRows, default_threads


class DataPhysics(StateRows):
    """N envs of one scene, each its own ``MjData``, stepped ``n_substeps`` physics steps per control step.

    Arrays (``N`` rows), refreshed after every step of an env: ``state`` (full physics state), ``sensordata``;
    ``ctrl`` holds the inputs (``mjData.ctrl``) applied over the next step. ``models`` holds one ``MjModel`` per
    env (per-episode parameters), ``datas`` the live ``MjData``.
    """

    def __init__(self, model: mujoco.MjModel, num_envs: int, n_substeps: int, nthread: int | None = None):
        self.num_envs = n = int(num_envs)
        self.n_substeps = int(n_substeps)
        self.nthread = default_threads(n) if nthread is None else max(1, int(nthread))
        self.models = [copy.deepcopy(model) for _ in range(n)]
        self.datas = [mujoco.MjData(m) for m in self.models]
        self.nstate = mujoco.mj_stateSize(model, FULL)
        self.nq, self.nv, self.nu, self.na = model.nq, model.nv, model.nu, model.na
        self.dt = float(model.opt.timestep)
        self.state = np.zeros((n, self.nstate))
        self.ctrl = np.zeros((n, model.nu))
        self.sensordata = np.zeros((n, model.nsensordata))
        self._warnings = np.zeros(n, dtype=np.int64)
        self._counters = [d.warning.number for d in self.datas]  # live views of each data's warning counters
        self._pool = ThreadPoolExecutor(self.nthread) if self.nthread > 1 else None

    # ------------------------------------------------------------- per env
    def load(self, i: int, data: mujoco.MjData) -> None:
        """Make env ``i``'s data a copy of ``data`` (after its reset: state, warm start, contacts, sensors)."""
        d = self.datas[i]
        mujoco.mj_copyData(d, self.models[i], data)
        self._counters[i] = d.warning.number
        self._warnings[i] = sum(self._counters[i].tolist())
        mujoco.mj_getState(self.models[i], d, self.state[i], FULL)
        self.ctrl[i] = d.ctrl
        self.sensordata[i] = d.sensordata

    # ---------------------------------------------------------------- step
    def step(self, idx: np.ndarray | None = None) -> np.ndarray:
        """Advance the envs ``idx`` (default: all) one control step with their ``ctrl`` rows; return their stability
        flags (the env runs its per-env queries of the new ``MjData``, ray casts and contacts, afterwards in the
        main thread)."""
        rows = np.arange(self.num_envs) if idx is None else np.asarray(idx)
        stable = np.ones(len(rows), dtype=bool)
        if not len(rows):
            return stable
        pos = rows.tolist()

        def run(part: range) -> None:
            models, datas, counters, nstep, na = self.models, self.datas, self._counters, self.n_substeps, self.na
            for k in part:
                i = pos[k]
                d = datas[i]
                d.ctrl[:] = self.ctrl[i]
                mujoco.mj_step(models[i], d, nstep=nstep)
                total = sum(counters[i].tolist())
                ok = total == self._warnings[i]
                self._warnings[i] = total
                if ok and na:
                    act = d.act
                    ok = math.isfinite(act.dot(act)) or math.isfinite(float(act.sum()))
                mujoco.mj_getState(models[i], d, self.state[i], FULL)
                self.sensordata[i] = d.sensordata
                stable[k] = ok

        n = len(pos)
        if self._pool is None or n < 2:
            run(range(n))
        else:
            t = min(self.nthread, n)
            list(self._pool.map(run, [range(j, n, t) for j in range(t)]))
        return stable

    def warning_text(self, i: int) -> str:
        """The MuJoCo warnings env ``i``'s data has counted (``MujocoTaskEnv._warning_text``'s wording)."""
        d = self.datas[i]
        names = [name[7:] for name, w in mujoco.mjtWarning.__members__.items() if name != "mjNWARNING"
                 and d.warning[int(w)].number > 0]
        return ", ".join(names) or "non-finite activation"

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
