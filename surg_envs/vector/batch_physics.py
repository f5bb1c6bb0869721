"""The batch core: N copies of one MuJoCo scene whose physics advances by one ``mujoco.rollout`` call per control
step, with the state kept as arrays.

State lives in ``(N, ...)`` arrays, never in per-env Python objects: the full physics state (``mjSTATE_FULLPHYSICS``:
time, qpos, qvel, act), the solver warm start, the controls and the sensor rows of the last substep (what the
single env's ``MjData`` holds after ``mj_step``: positions and velocities after the last integration, sensors and
derived quantities from the state before it). Per-env model parameters that an episode draws (the wall stiffness,
the robot base position) live in one ``MjModel`` per env, which ``mujoco.rollout`` accepts as a list; a GPU
backend (MuJoCo Warp, MJX) would hold them as batched model fields instead. ``mujoco.rollout`` runs the envs on a
persistent thread pool; its per-thread ``MjData`` are scratch.

Warm start: ``mujoco.rollout`` returns no solver warm start, so the next step starts from the finite-difference
estimate ``(qvel_n - qvel_{n-1}) / dt`` of the last substeps; the constraint solver converges from it to the same
solution as the single env's warm start within ~1e-13 (``tests/test_vector_envs.py`` compares trajectories).

Read-out sensors: everything the task needs from the last substep's state that is not in the state vector (site
poses, the instrument's centre of mass, the tip's twist, the arm's joint frames) is added to the model as MuJoCo
sensors (:func:`add_readout_sensors`), so ``mujoco.rollout``'s sensor output carries it; sensors do not act on the
dynamics.
"""

from __future__ import annotations

import copy
import os

import mujoco
import numpy as np
from mujoco import rollout

FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
CTRL = mujoco.mjtState.mjSTATE_CTRL.value
_S = mujoco.mjtSensor
_O = mujoco.mjtObj
#: read-out sensor kinds: name suffix -> (sensor type, dimension)
READOUTS = {"pos": (_S.mjSENS_FRAMEPOS, 3), "xaxis": (_S.mjSENS_FRAMEXAXIS, 3), "yaxis": (_S.mjSENS_FRAMEYAXIS, 3),
            "zaxis": (_S.mjSENS_FRAMEZAXIS, 3), "linvel": (_S.mjSENS_VELOCIMETER, 3), "angvel": (_S.mjSENS_GYRO, 3),
            "com": (_S.mjSENS_SUBTREECOM, 3)}
_OBJ = {"site": _O.mjOBJ_SITE, "xbody": _O.mjOBJ_XBODY, "body": _O.mjOBJ_BODY}


def readout_name(objname: str, kind: str) -> str:
    return f"_readout_{objname}_{kind}"


def add_readout_sensors(spec: mujoco.MjSpec, readouts: list[tuple[str, str, str]]) -> None:
    """Add noise-free sensors ``(objtype, objname, kind)`` (kind: a key of :data:`READOUTS`) to a spec."""
    for objtype, objname, kind in readouts:
        stype, _ = READOUTS[kind]
        s = spec.add_sensor()
        s.name = readout_name(objname, kind)
        s.type = stype
        if stype in (_S.mjSENS_VELOCIMETER, _S.mjSENS_GYRO):
            s.objtype = _O.mjOBJ_SITE
        else:
            s.objtype = _OBJ[objtype]
        s.objname = objname


def sensor_slice(model: mujoco.MjModel, name: str) -> slice:
    s = model.sensor(name)
    return slice(int(s.adr[0]), int(s.adr[0] + s.dim[0]))


def default_threads(num_envs: int) -> int:
    return max(1, min(os.cpu_count() or 1, num_envs))


class StateRows:
    """The time and positions of a batch core's ``(N, nstate)`` full physics states (``state``, ``nq``)."""

    @property
    def time(self) -> np.ndarray:
        return self.state[:, 0]

    @property
    def qpos(self) -> np.ndarray:
        return self.state[:, 1:1 + self.nq]


class BatchPhysics(StateRows):
    """N envs of one scene stepped ``n_substeps`` physics steps per control step by ``mujoco.rollout``.

    Arrays (``N`` rows): ``state`` (full physics state), ``warmstart`` (``qacc_warmstart``), ``ctrl`` (the inputs
    of ``control_spec``, in MuJoCo's state order),
    ``sensordata`` (the last substep's sensor row). ``models`` holds one ``MjModel`` per env.
    """

    def __init__(self, model: mujoco.MjModel, num_envs: int, n_substeps: int, nthread: int | None = None,
                 control_spec: int = CTRL, models: list[mujoco.MjModel] | None = None):
        self.num_envs = int(num_envs)
        #: the user inputs held over a control step (``mjtState`` bits: ``mjSTATE_CTRL`` for the trocar arm's
        #: actuators; the heart's applied generalised force and mocap pose)
        self.control_spec = int(control_spec)
        self.n_substeps = int(n_substeps)
        self.nthread = default_threads(self.num_envs) if nthread is None else int(nthread)
        #: one model per env: copies of ``model``, or ``models`` (shared, not copied: another core's per-env models)
        self.models = models if models is not None else [copy.deepcopy(model) for _ in range(self.num_envs)]
        m = model
        self.nstate = mujoco.mj_stateSize(m, FULL)
        self.nq, self.nv, self.nu, self.na = m.nq, m.nv, m.nu, m.na
        self.dt = float(m.opt.timestep)
        self._qvel = slice(1 + m.nq, 1 + m.nq + m.nv)
        self._act = slice(1 + m.nq + m.nv, 1 + m.nq + m.nv + m.na)
        n = self.num_envs
        self.state = np.zeros((n, self.nstate))
        self.warmstart = np.zeros((n, m.nv))
        self.nctrl = mujoco.mj_stateSize(m, self.control_spec)
        self.ctrl = np.zeros((n, self.nctrl))
        self.sensordata = np.zeros((n, m.nsensordata))
        self.pre_last = np.zeros((n, self.nstate))
        self.last_ctrl = np.zeros((n, self.nctrl))
        self._out_state = np.zeros((n, self.n_substeps, self.nstate))
        self._out_sensor = np.zeros((n, self.n_substeps, m.nsensordata))
        self._control = np.zeros((n, self.n_substeps, self.nctrl))
        self._pool = rollout.Rollout(nthread=self.nthread if self.nthread > 1 else 0)
        self._scratch = [mujoco.MjData(m) for _ in range(max(1, self.nthread))]

    # ------------------------------------------------------------- per env
    def load(self, i: int, data: mujoco.MjData) -> None:
        """Copy env ``i``'s state, warm start, controls and sensors from an ``MjData`` (after its reset)."""
        mujoco.mj_getState(self.models[i], data, self.state[i], FULL)
        self.warmstart[i] = data.qacc_warmstart
        mujoco.mj_getState(self.models[i], data, self.ctrl[i], self.control_spec)
        self.sensordata[i] = data.sensordata

    @property
    def qvel(self) -> np.ndarray:
        return self.state[:, self._qvel]

    # ---------------------------------------------------------------- step
    def step(self, idx: np.ndarray | None = None) -> np.ndarray:
        """Advance the envs ``idx`` (default: all) one control step; return their stability flags: False where
        MuJoCo reset the state during the step (its NaN/huge-value checks restart the clock) or an activation is
        not finite."""
        if idx is None or len(idx) == self.num_envs:
            models, state0, warm = self.models, self.state, self.warmstart
            ctrl, out_s, out_d = self.ctrl, self._out_state, self._out_sensor
            control = self._control
            control[:] = ctrl[:, None, :]
            rows = slice(None)
            n = self.num_envs
        else:
            rows = idx
            n = len(idx)
            models = [self.models[i] for i in idx]
            state0, warm, ctrl = self.state[idx], self.warmstart[idx], self.ctrl[idx]
            out_s, out_d = self._out_state[:n], self._out_sensor[:n]
            control = np.repeat(ctrl[:, None, :], self.n_substeps, axis=1)
        if n == 0:
            return np.ones(0, dtype=bool)
        t_expected = state0[:, 0] + self.n_substeps * self.dt
        self._pool.rollout(models, self._scratch, np.ascontiguousarray(state0), control, control_spec=self.control_spec, skip_checks=True,
                           nstep=self.n_substeps, initial_warmstart=np.ascontiguousarray(warm), state=out_s,
                           sensordata=out_d, chunk_size=max(1, n // (max(1, self.nthread) * 4)))
        last = out_s[:, -1]
        stable = np.abs(last[:, 0] - t_expected) <= 1e-9
        if self.na:
            stable &= np.isfinite(last[:, self._act]).all(axis=1)
        self.state[rows] = last
        self.sensordata[rows] = out_d[:, -1]
        # the state before the last substep and the inputs held: the last substep's qacc can be recomputed from
        # them bit for bit (``mj_forward``) by an env that continues one row outside the rollout
        self.pre_last[rows] = out_s[:, -2] if self.n_substeps > 1 else state0
        self.last_ctrl[rows] = ctrl
        if self.n_substeps > 1:
            self.warmstart[rows] = (last[:, self._qvel] - out_s[:, -2, self._qvel]) / self.dt
        else:
            self.warmstart[rows] = 0.0
        return stable

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None
