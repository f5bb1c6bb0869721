"""Sweep-and-suction: the cleaning controller of CleaningSuction-v0 (Krupa et al., Introduction and Fig. 1).

"The surgeon delimits the surface to be cleaned up on the screen and the robot autonomously performs the
cleaning-suction process": first a boustrophedon sweep of the irrigation jet over the outlined region, then suction
of the remaining liquid, pool by pool.

* **Identification** (Eq. 8, :class:`baselines.clamping.image_jacobian.ProbeIdentifier`): constant-velocity probes on
  ``omega_x`` and ``omega_y`` identify the ``(u_c, v_c)`` block of the image Jacobian (``J_i12, J_i13, J_i22,
  J_i23``, the entries of the clamping controller's second stage). The spot centre ``(u_c, v_c)`` is the image of the
  shaft axis on the tissue, i.e. of the jet's impact.
* **Sweep**: waypoints from :func:`surg_envs.geometry.polygon.raster_waypoints` over the outline seen in the
  observation, tracked by Eq. 9 on that block, ``W* = J^-1 sat(lambda (p* - p))`` with the image velocity
  saturated at ``sweep_speed_px`` (so the jet's speed over the tissue, hence its dwell, is set in the image); the pump
  irrigates throughout.
* **Suction**: after ``settle_s`` (the liquid runs and pools), pools are read from the observation's image-space
  liquid map (4-connected blocks above ``pool_min_ul``) and visited in order of volume, each at its wettest block
  (the low point its liquid drains to), the spot aimed at the volume-weighted centroid of that block and its 8
  neighbours (``aim="local_centroid"``: towards the side of the block the liquid lies on; ``"centre"``: the block
  centre, the v0 behaviour): servo the spot there with the nozzle lifted clear of the tissue
  (moving the spot by dead reckoning with the identified Jacobian while it is hidden, backing up along the shaft if
  the F/T sensor feels the tissue on the way), descend along the shaft until the F/T sensor feels the tissue (axial
  change above ``touch_N``; fast down to ``slow_zone`` above the last touch point, slowly below), retract for
  ``retract_s``, then hold still with the pump reversed while the observed suction rate (the decrease of the map's
  total volume over ``stall_s``) stays above ``stall_fraction`` of the pump's rate and the block is wet, at most
  ``suck_max_s``; lift ``lift_clearance`` and pick the largest pool's wettest block again. A block the spot cannot
  reach in ``approach_max_s`` is skipped. When no pool is left (or after ``max_visits``) the pump stops and the
  tool holds still.

Every 4-DOF command ``W*`` goes through the trocar force loop of Eq. 5 (:class:`baselines.trocar.compliance.
TrocarCompliance` with the Appendix 1 least-squares depth estimate), as the clamping controller does; the
comparator ``sweep_no_force`` pivots about a constant depth ``d0`` with no force feedback.

The policy reads only the observation and ``policy_params()``.
"""

from __future__ import annotations

import math
from types import MappingProxyType

import numpy as np

from baselines.clamping.image_jacobian import OMEGA_X, OMEGA_Y, STAGE_ENTRIES, U_C, V_C, ProbeIdentifier, \
    probes_for_entries
from baselines.clamping.visual_servo import eq9_command
from baselines.trocar.compliance import TrocarCompliance
from baselines.trocar.depth_estimation import ConstantDepth, LeastSquaresDepth
from surg_envs.geometry.polygon import raster_waypoints
from surg_envs.policy import Policy

UV = (U_C, V_C)
AIMS = ("local_centroid", "centre")
SWEEP_DOFS = (OMEGA_X, OMEGA_Y)


def pools_from_map(liquid_map: np.ndarray, min_ul: float) -> list[tuple[float, float, float, tuple[int, int]]]:
    """Pools of an image-space liquid map (rows x cols, uL per block): 4-connected sets of blocks above ``min_ul``,
    as ``(volume uL, row, col, wettest)`` (volume-weighted centroid, in block units; ``wettest`` the ``(row, col)``
    of the pool's block holding the most liquid), sorted by decreasing volume."""
    wet = liquid_map > min_ul
    labels = -np.ones(liquid_map.shape, dtype=int)
    pools = []
    for start in zip(*np.nonzero(wet)):
        if labels[start] >= 0:
            continue
        stack, cells = [start], []
        labels[start] = len(pools)
        while stack:
            r, c = stack.pop()
            cells.append((r, c))
            for rr, cc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
                if 0 <= rr < wet.shape[0] and 0 <= cc < wet.shape[1] and wet[rr, cc] and labels[rr, cc] < 0:
                    labels[rr, cc] = len(pools)
                    stack.append((rr, cc))
        rc = np.array(cells, dtype=float)
        w = liquid_map[tuple(rc.astype(int).T)]
        r0, c0 = cells[int(np.argmax(w))]
        pools.append((float(w.sum()), float(w @ rc[:, 0] / w.sum()), float(w @ rc[:, 1] / w.sum()),
                      (int(r0), int(c0))))
    return sorted(pools, key=lambda p: -p[0])


class SweepAndSuctionPolicy(Policy):
    """Identification, raster sweep with irrigation, suction of the pools by volume; Eq. 5 force loop around it.

    Parameters: ``k`` (force-loop damping, 1e-3 m/(s N)), ``d0`` (initial depth estimate, 0.08 m), ``force_loop``
    (True), ``spacing_px`` (sweep line spacing, 16), ``sweep_speed_px`` (40 px/s), ``gain`` lambda (2.0 1/s),
    ``inset_px`` (raster line ends inside the outline, 3), ``tol_px`` (waypoint reached, 6), ``probe_speed``
    (1.5 deg/s), ``probe_s`` (1.0 s), ``settle_s`` (2.0 s), ``pool_min_ul`` (40 uL per block), ``descend_speed``
    (6 mm/s), ``touch_N`` (0.25 N), ``retract_s`` (0.4 s), ``suck_max_s`` (30 s), ``stall_s`` (1 s),
    ``stall_fraction`` (0.08), ``lift_speed`` (20 mm/s, also the fast descent), ``lift_clearance`` (20 mm),
    ``max_clearance`` (50 mm), ``slow_zone`` (10 mm), ``ft_reference_s`` (0.2 s: the axial F/T reference is taken
    once the descent moves), ``approach_speed_px`` (120 px/s), ``approach_max_s`` (6 s), ``descend_max_s`` (20 s),
    ``max_visits`` (60), ``aim`` (``"local_centroid"``; ``"centre"``: the v0 behaviour, kept for the v0 golden).
    """

    name = "sweep_and_suction"
    supported_envs = ()
    requires_env_params = frozenset({"control_dt", "obs_layout", "twist_scale", "shaft_length", "action_mode",
                                     "image_size", "map_shape", "suction_rate"})
    requires_action_mode = "tip_twist"
    defaults = MappingProxyType({
        "k": 1e-3, "d0": 0.08, "force_loop": True, "spacing_px": 16.0, "inset_px": 3.0, "sweep_speed_px": 40.0, "gain": 2.0,
        "tol_px": 6.0, "probe_speed": math.radians(1.5), "probe_s": 1.0, "settle_s": 2.0, "pool_min_ul": 40.0,
        "descend_speed": 0.006, "touch_N": 0.25, "retract_s": 0.4, "suck_max_s": 30.0, "stall_s": 1.0,
        "stall_fraction": 0.08, "lift_speed": 0.02, "lift_clearance": 0.02, "max_clearance": 0.05, "slow_zone": 0.01, "ft_reference_s": 0.2, "approach_speed_px": 120.0,
        "approach_max_s": 6.0, "descend_max_s": 20.0, "max_visits": 60, "aim": "local_centroid"})

    def __init__(self, observation_space, action_space, env_params=None, **params):
        super().__init__(observation_space, action_space, env_params, **params)
        p, q = self.env_params, self.params
        for name in ("spacing_px", "sweep_speed_px", "gain", "tol_px", "probe_speed", "probe_s", "descend_speed",
                     "touch_N"):
            if not q[name] > 0:
                raise ValueError(f"{name} must be > 0, got {q[name]!r}")
        if q["aim"] not in AIMS:
            raise ValueError(f"aim must be one of {AIMS}, got {q['aim']!r}")
        if not 0.0 <= q["d0"] <= p["shaft_length"]:
            raise ValueError(f"d0 must be in [0, {p['shaft_length']}] m, got {q['d0']}")
        lay = p["obs_layout"]
        self._sl = {name: slice(*lay[name]) for name in ("ft_force", "ft_torque", "features", "feature_valid",
                                                          "outline_n", "outline", "liquid_map")}
        self.dt = float(p["control_dt"])
        self.width, self.height = p["image_size"]
        self.map_shape = tuple(p["map_shape"])
        self.suction_ul_s = float(p["suction_rate"]) * 1e9  # the pump's suction rate, uL/s
        self._inv_scale = 1.0 / np.asarray(p["twist_scale"], dtype=float)
        if q["force_loop"]:
            depth = LeastSquaresDepth(q["d0"], self.dt, p["shaft_length"])
            self.compliance = TrocarCompliance(q["k"], depth)
        else:
            self.compliance = TrocarCompliance(0.0, ConstantDepth(q["d0"], self.dt))

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.compliance.reset()
        q = self.params
        self.phase = "identify"
        self.J = np.zeros((4, 4))
        speeds = np.full(4, q["probe_speed"])
        self.identifier = ProbeIdentifier(probes_for_entries(STAGE_ENTRIES["uv"], speeds, q["probe_s"]))
        self.waypoints = None
        self.index = 0
        self.timer = 0.0
        self.pool = None
        self.target = None
        self.aim = None  # (row, col) in block units the spot is servoed to for the target block
        self.visits = 0
        self.unreachable = set()
        self.spot = np.zeros(2)  # (u_c, v_c) last measured or dead-reckoned
        self.history = []
        self.f_z0 = None
        self.f0 = np.zeros(3)
        self.clearance = None  # m above the last touch point (None before the first touch)

    # ------------------------------------------------------------------ helpers
    def _servo(self, s, target, cap: float | None = None) -> np.ndarray:
        """Eq. 9 on the (u_c, v_c) block with the image velocity saturated at ``cap`` (default ``sweep_speed_px``)."""
        e = np.zeros(4)
        e[list(UV)] = np.asarray(target) - s[list(UV)]
        rate = self.params["gain"] * e
        norm = math.hypot(rate[0], rate[1])
        cap = self.params["sweep_speed_px"] if cap is None else cap
        if norm > cap:
            rate *= cap / norm
        return eq9_command(self.J, rate, 1.0, UV, SWEEP_DOFS)

    def _block_to_px(self, row: float, col: float) -> np.ndarray:
        mr, mc = self.map_shape
        return np.array([(col + 0.5) * self.width / mc, (row + 0.5) * self.height / mr])

    def _liquid_map(self, obs) -> np.ndarray:
        return obs[self._sl["liquid_map"]].reshape(self.map_shape)

    def _pools(self, obs) -> list:
        return pools_from_map(self._liquid_map(obs), self.params["pool_min_ul"])

    # ------------------------------------------------------------------ act
    def act(self, observation: np.ndarray) -> np.ndarray:
        obs = np.asarray(observation, dtype=float)
        s = obs[self._sl["features"]]
        valid = obs[self._sl["feature_valid"]] > 0.5
        f = obs[self._sl["ft_force"]]
        w, pump = self._command(obs, s, valid, f)
        twist = self.compliance.tip_twist(f[:2], obs[self._sl["ft_torque"]][:2], w)
        self._estimates = {"d_hat": self.compliance.d_hat}
        a = np.empty(7, dtype=np.float32)
        a[:6] = np.clip(twist * self._inv_scale, -1.0, 1.0)
        a[6] = pump
        return a

    def _command(self, obs, s, valid, f) -> tuple[np.ndarray, float]:
        q, dt = self.params, self.dt
        zero = np.zeros(4)
        if self.phase == "identify":
            w = self.identifier.step(s, dt, valid)
            if w is not None:
                return w, 0.0
            if self.identifier.failed:
                self.phase = "done"
                return zero, 0.0
            self.J = self.identifier.fill(self.J)
            n = int(round(obs[self._sl["outline_n"]][0]))
            outline = obs[self._sl["outline"]].reshape(-1, 2)[:n]
            self.waypoints = raster_waypoints(outline, q["spacing_px"], step=q["spacing_px"], inset=q["inset_px"])
            self.phase = "sweep"
        if self.phase == "sweep":
            if not valid[[U_C, V_C]].all():
                return zero, 1.0
            target = self.waypoints[self.index]
            if math.hypot(*(target - s[list(UV)])) < q["tol_px"]:
                self.index += 1
                if self.index == len(self.waypoints):
                    self.phase, self.timer = "settle", 0.0
                    return zero, 0.0
                target = self.waypoints[self.index]
            return self._servo(s, target), 1.0
        self.timer += dt
        if self.phase == "settle":
            if valid[[U_C, V_C]].all():
                self.spot = s[list(UV)].copy()
            if self.timer >= q["settle_s"]:
                self.f0 = f.copy()
                self._next_target(obs)
            return zero, 0.0
        if self.phase == "approach":  # spot onto the target block, the nozzle lifted clear of the tissue
            target = self._block_to_px(*self.aim)
            if valid[[U_C, V_C]].all():
                self.spot = s[list(UV)].copy()
            if math.hypot(*(target - self.spot)) < q["tol_px"] and valid[[U_C, V_C]].all():
                self.phase, self.timer = "descend", 0.0
                return zero, 0.0
            if self.timer > q["approach_max_s"]:  # the spot cannot get there (off the organ): another target
                self.unreachable.add(self.target)
                self.phase, self.timer = "lift", 0.0
                return zero, 0.0
            # hidden spot (organ or tool in the way): dead reckoning with the identified Jacobian block
            sp = np.zeros(4)
            sp[list(UV)] = self.spot
            w = self._servo(sp, target, q["approach_speed_px"])
            self.spot = self.spot + (self.J[np.ix_(UV, SWEEP_DOFS)] @ w[list(SWEEP_DOFS)]) * dt
            if self.clearance is not None and self.clearance < q["max_clearance"] \
                    and np.linalg.norm(f - self.f0) > q["touch_N"]:
                w[0] = self._move(-q["lift_speed"])[0]  # brushing the tissue on the way: up along the shaft
            return w, 0.0
        if self.phase == "descend":  # along the shaft until the F/T sensor feels the tissue
            if self.timer <= q["ft_reference_s"]:  # the axial reading once moving (the start's transient passed)
                self.f_z0 = f[2]
            elif abs(f[2] - self.f_z0) > q["touch_N"] or self.timer > q["descend_max_s"]:
                self.phase, self.timer, self.clearance = "retract", 0.0, 0.0
                return zero, 0.0
            fast = self.clearance is not None and self.clearance > q["slow_zone"]
            return self._move(q["lift_speed"] if fast else q["descend_speed"]), 0.0
        if self.phase == "retract":  # clearance above the tissue: the nozzle must not suck it
            if self.timer >= q["retract_s"]:
                self.phase, self.timer, self.history = "suck", 0.0, []
            return self._move(-q["descend_speed"]), 0.0
        if self.phase == "suck":  # hold still over the low point, pump reversed, while it is where the liquid is
            lm = self._liquid_map(obs)
            self.history.append(float(lm.sum()))
            lag = int(round(q["stall_s"] / dt))
            here = lm[self.target]
            done = here < q["pool_min_ul"] or self.timer >= q["suck_max_s"]
            if len(self.history) > lag:  # drained here (no inflow) or the liquid now lies deeper elsewhere
                rate = (self.history[-1 - lag] - self.history[-1]) / q["stall_s"]
                done = done or rate < q["stall_fraction"] * self.suction_ul_s
            if done:
                self.visits += 1
                self.phase, self.timer = "lift", 0.0
                return zero, 0.0
            return zero, -1.0
        if self.phase == "lift":  # up along the shaft before moving to the next target
            if self.clearance >= q["lift_clearance"]:
                self.f0 = f.copy()
                self._next_target(obs)
                return zero, 0.0
            return self._move(-q["lift_speed"]), 0.0
        return zero, 0.0

    def _move(self, speed: float) -> np.ndarray:
        """Along the shaft at ``speed`` (m/s, > 0 towards the tissue), keeping count of the clearance above the last
        touch point."""
        if self.clearance is not None:
            self.clearance -= speed * self.dt
        return np.array([speed, 0.0, 0.0, 0.0])

    def _next_target(self, obs) -> None:
        """The wettest block (the low point the liquid drains to) of the largest pool still seen, or done."""
        pools = self._pools(obs)
        if not pools or self.visits >= self.params["max_visits"]:
            self.phase = "done"
            return
        lm = self._liquid_map(obs)
        self.pool = pools[0]
        self.target = pools[0][3]
        if self.target in self.unreachable:  # the wettest block of the pool the spot can reach
            blocks = [b for b in zip(*np.nonzero(lm > self.params["pool_min_ul"])) if tuple(map(int, b))
                      not in self.unreachable]
            if not blocks:
                self.phase = "done"
                return
            self.target = tuple(map(int, max(blocks, key=lambda b: lm[b])))
        self.aim = self._aim_at(self.target, lm)
        self.phase, self.timer = "approach", 0.0

    def _aim_at(self, block, lm) -> tuple[float, float]:
        """Where in block units to put the spot for ``block``: its centre (``aim="centre"``), or
        (``aim="local_centroid"``) the volume-weighted centroid of the block and its 8 neighbours, which moves the
        nozzle from the block centre towards the side of the block the liquid lies on (a pool along a block edge)."""
        if self.params["aim"] == "centre":
            return float(block[0]), float(block[1])
        r0, c0 = block
        rows = slice(max(r0 - 1, 0), min(r0 + 2, lm.shape[0]))
        cols = slice(max(c0 - 1, 0), min(c0 + 2, lm.shape[1]))
        w = np.maximum(lm[rows, cols], 0.0)
        rr, cc = np.mgrid[rows, cols]
        total = float(w.sum())
        if total <= 0.0:
            return float(r0), float(c0)
        return float((w * rr).sum() / total), float((w * cc).sum() / total)


class SweepNoForcePolicy(SweepAndSuctionPolicy):
    """The comparator: the same sweep and suction, pivoting about the constant depth ``d0`` with no trocar force
    feedback (``force_loop=False``)."""

    name = "sweep_no_force"
    defaults = MappingProxyType({**SweepAndSuctionPolicy.defaults, "force_loop": False})
