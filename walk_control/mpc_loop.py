"""The MPC (Sec. 3.1) against its own LIPM: :func:`run_mpc_model_walk`.

The pattern generator's plan, :class:`MpcStage` and the LIPM as the plant (the MPC's state
*is* the plant's state; a push is a jump of the CoM velocity, entered as the observer error
``e_k`` of that cycle). Deterministic and fast: the QP timing benchmark (``nao-walk bench
mpc``) and the closed-loop tests run it. ``shadow`` backends solve every cycle's QPs as well
(same problems, their times logged, their solutions unused). Against the simulated Nao the
MPC runs in :func:`walk_control.walk_loop.run_walk` (``controller="mpc"``) and in the graph
(``zmp_controller`` ``controller: mpc``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from walk_control.core.foot_timeline import FootTimeline
from walk_control.core.mpc import MpcParams, load_mpc_params
from walk_control.core.mpc_qp import QpSolver
from walk_control.core.mpc_stage import FootModification, MpcStage
from walk_control.core.stages import FeedbackParams, WalkParams, load_walk_params
from walk_control.core.walk_planner import WalkPlanner

Profile = Callable[[float], tuple[float, float, float]]

#: No sensors: the model loop's MPC state is the plant state.
NO_FEEDBACK = FeedbackParams(zmp_source="none", com_source="none")


def apply_to_plan(planner: WalkPlanner, k: int, mod: FootModification) -> bool:
    """Write the MPC's modification of the next footstep into the plan (that footstep and all
    later ones move, Fig. 5.5 semantics); ``False`` if that footstep is no longer modifiable."""
    for f in planner.stage.plan.footsteps():
        if int(f.side) == mod.side and f.k_land == mod.k_touchdown and f.k_land > k:
            planner.pattern.apply_modification(f.index, mod.offset)
            return True
    return False


@dataclass
class MpcWalkLog:
    """Per-cycle records of an MPC walk (lists; :meth:`arrays` stacks them)."""

    t: list[float] = field(default_factory=list)
    com: list[np.ndarray] = field(default_factory=list)  # model CoM of x̂_{k+1}
    com_vel: list[np.ndarray] = field(default_factory=list)
    zmp: list[np.ndarray] = field(default_factory=list)  # model ZMP of x̂_{k+1}
    zmp_ref: list[np.ndarray] = field(default_factory=list)  # plan's reference at k+1
    stance: list[np.ndarray] = field(default_factory=list)  # (x, y) of the QP's stance foot
    capture_point: list[np.ndarray] = field(default_factory=list)
    status: list[str] = field(default_factory=list)
    cycle_s: list[float] = field(default_factory=list)  # the stage's whole step, wall time
    cycle_cpu_s: list[float] = field(default_factory=list)  # ... CPU time of this thread
    iterations: list[int] = field(default_factory=list)  # active-set iterations (-1: unknown)
    solve_s: list[float] = field(default_factory=list)  # its QP solves
    solve_cpu_s: list[float] = field(default_factory=list)
    shadow_s: dict[str, list[float]] = field(default_factory=dict)
    shadow_cpu_s: dict[str, list[float]] = field(default_factory=dict)
    shadow_internal_s: dict[str, list[float]] = field(default_factory=dict)  # solver's own
    shadow_status: dict[str, list[str]] = field(default_factory=dict)
    support_change: list[bool] = field(default_factory=list)
    push: list[bool] = field(default_factory=list)
    new_configuration: list[bool] = field(default_factory=list)  # constraint matrix built
    modifications: list[tuple[float, int, int, float, float]] = field(default_factory=list)
    causes: list[tuple[float, str]] = field(default_factory=list)
    fell: bool = False
    fall_time: float = math.nan
    diagnostics: dict = field(default_factory=dict)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {}
        for k, v in self.__dict__.items():
            if isinstance(v, list) and v and k not in ("modifications", "causes", "status"):
                out[k] = np.asarray(v)
        return out


def run_mpc_model_walk(
    profile: Profile,
    duration: float,
    pushes: Mapping[float, Sequence[float]] | None = None,
    params: MpcParams | None = None,
    planner_params: WalkParams | None = None,
    solver: QpSolver | None = None,
    shadow: Mapping[str, QpSolver] | None = None,
    fall_distance: float = 0.15,
    stop_on_fall: bool = True,
    on_tick: Callable[[int], None] | None = None,
) -> MpcWalkLog:
    """Walk ``profile(t) -> (v_x, v_y, ω)`` for ``duration`` s with the LIPM as the plant.

    ``pushes``: time [s] → CoM velocity change ``(Δv_x, Δv_y)`` [m/s] (an impulse ``J = m Δv``).
    A fall: the capture point ``ξ = c + ċ/ω`` more than ``fall_distance`` from the stance foot
    (outside the support ``ξ`` diverges exponentially; the threshold only sets when it counts).
    """
    p = params or load_mpc_params()
    stage = MpcStage(p, feedback=NO_FEEDBACK, solver=solver)
    planner = WalkPlanner(planner_params or load_walk_params())
    dt = p.dt
    push_at = {round(t / dt): np.asarray(v, float) for t, v in (pushes or {}).items()}
    log = MpcWalkLog()
    shadow = dict(shadow or {})
    for name in shadow:
        log.shadow_s[name] = []
        log.shadow_cpu_s[name] = []
        log.shadow_internal_s[name] = []
        log.shadow_status[name] = []
    omega = p.omega
    prev_stance = None
    for k in range(round(duration / dt)):
        t = k * dt
        out = planner.tick(k, profile(t))
        timeline = FootTimeline.from_plan(out.plan)
        e = np.zeros((3, 2))
        dv = push_at.get(k)
        if dv is not None:
            e[1] = dv
        misses = stage.controller.cache_misses
        cpu = time.thread_time()
        tic = time.perf_counter()
        res, _feet, mod = stage.plan_step(out.zmp_ref, timeline, e)
        log.cycle_s.append(time.perf_counter() - tic)
        log.cycle_cpu_s.append(time.thread_time() - cpu)
        log.iterations.append(res.iterations)
        log.new_configuration.append(stage.controller.cache_misses > misses)
        for name, backend in shadow.items():
            total, cpu, own, status = 0.0, 0.0, 0.0, "optimal"
            for _kind, problem, warm in stage.controller.last_problems:
                sol = backend.solve(problem, warm)
                total += sol.solve_time
                cpu += sol.cpu_time
                own += sol.internal_time
                if not sol.ok:
                    status = sol.status
            log.shadow_s[name].append(total)
            log.shadow_cpu_s[name].append(cpu)
            log.shadow_internal_s[name].append(own)
            log.shadow_status[name].append(status)
        if mod is not None:
            if apply_to_plan(planner, k, mod):
                log.modifications.append((t, mod.side, mod.k_touchdown, *mod.offset.tolist()))
            else:
                stage.not_applied(mod)
        x = res.state_next
        stance = res.feet[0]
        log.t.append(t)
        log.com.append(x[0].copy())
        log.com_vel.append(x[1].copy())
        log.zmp.append(res.zmp_next.copy())
        log.zmp_ref.append(out.zmp_ref[1].copy())
        log.stance.append(stance.copy())
        cp = x[0] + x[1] / omega
        log.capture_point.append(cp)
        log.status.append(res.status)
        log.solve_s.append(res.solve_time)
        log.solve_cpu_s.append(res.solve_cpu)
        log.support_change.append(
            prev_stance is not None and bool(np.any(np.abs(prev_stance - res.feet_ref[0]) > 1e-9))
        )
        prev_stance = res.feet_ref[0].copy()
        log.push.append(dv is not None)
        if res.status != "optimal":
            log.causes.append((t, res.cause))
        if on_tick is not None:
            on_tick(k)
        if not np.all(np.isfinite(cp)) or np.hypot(*(cp - stance)) > fall_distance:
            log.fell = True
            log.fall_time = t
            if stop_on_fall:
                break
    log.diagnostics = stage.diagnostics
    return log
