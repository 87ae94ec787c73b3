"""``python -m ppc_opt.example_correction``: one correction of a dynamics-blind chunk, explained in a table.

A scripted planner looks at the object once and plans a 16-step chunk toward where the
object *was* (dynamics-blind, the blind spot PPC addresses). The object moves at
5 cm/s. The table compares, over the executed window, the bare chunk with the
``closed`` and ``qp`` corrections: the tracking error is the distance between the
executed TCP path and the plan carried along with the target (waypoint ``j`` of the
plan plus ``j`` steps of target motion: what the SPEC §2 cost penalises), and the
distance to the object at the end of the window. A second scene is fast enough that
the 1 m/s (per axis) speed bound binds, where ``qp`` differs from ``closed``.

No simulator, no downloads; runs in about a second.
"""
from __future__ import annotations

import numpy as np

from ppc_opt.config import PPCConfig
from ppc_opt.correct import Correction, correct

#: The control period (s): PPCConfig's, the one definition.
DT_S = PPCConfig().dt_s


def blind_chunk(tcp: np.ndarray, target: np.ndarray, speed_mps: float, T: int = 16) -> np.ndarray:
    """A 16-step chunk toward a static snapshot of the target at ``speed_mps``, gripper open."""
    step = speed_mps * DT_S
    offset = target - tcp
    dist = float(np.linalg.norm(offset))
    chunk = np.zeros((T, 7))
    if dist == 0.0:  # already at the target: hold still, gripper open
        chunk[:, 6] = 1.0
        return chunk
    remaining = dist
    for k in range(T):
        move = min(step, remaining)
        chunk[k, :3] = offset / dist * move
        remaining -= move
    chunk[:, 6] = 1.0
    return chunk


def tracking(chunk_xyz: np.ndarray, plan_xyz: np.ndarray, tcp: np.ndarray, obj: np.ndarray,
             v: np.ndarray) -> tuple[float, float, float]:
    """(mean, final) error to the plan carried with the target, and final distance to the object (mm)."""
    n = chunk_xyz.shape[0]
    j = np.arange(1, n + 1)[:, None]
    executed = tcp + np.cumsum(chunk_xyz, axis=0)
    carried = tcp + np.cumsum(plan_xyz[:n], axis=0) + j * v
    err = np.linalg.norm(executed - carried, axis=1) * 1e3
    dist = float(np.linalg.norm(executed[-1] - (obj + n * v))) * 1e3
    return float(err.mean()), float(err[-1]), dist


def scene(title: str, speed_mps: float, obj_speed_mps: float) -> tuple[str, list[list[str]]]:
    tcp = np.array([0.0, -0.10, 0.15])
    obj = np.array([0.10, 0.05, 0.05])
    v = np.array([0.0, obj_speed_mps * DT_S, 0.0])
    chunk = blind_chunk(tcp, obj, speed_mps)
    cfg = PPCConfig()
    rows = []
    bare_n = cfg.H_eff
    m, f, d = tracking(chunk[:bare_n, :3], chunk[:, :3], tcp, obj, v)
    speed = np.abs(chunk[:bare_n, :3]).max() / DT_S
    rows.append(["bare chunk", "1.000", str(bare_n), f"{m:.1f}", f"{f:.1f}", f"{d:.1f}", "-", "-", "-",
                 f"{speed:.2f}"])
    for mode in ("closed", "qp"):
        # Median of 21 warm calls (the first call builds caches and the solver workspace).
        correct(chunk, v, mode=mode, tcp=tcp, config=cfg)
        calls: list[Correction] = [correct(chunk, v, mode=mode, tcp=tcp, config=cfg) for _ in range(21)]
        c = calls[0]
        time_us = float(np.median([r.time_s for r in calls])) * 1e6
        m, f, d = tracking(c.chunk[:, :3], chunk[:, :3], tcp, obj, v)
        speed = np.abs(c.chunk[:, :3]).max() / DT_S                  # the vmax box is per axis
        rows.append([mode, f"{c.alpha:.3f}", str(c.k_exec), f"{m:.1f}", f"{f:.1f}", f"{d:.1f}",
                     ", ".join(c.active_constraints) or "none", f"{c.status} / {c.solver_status or '-'}",
                     f"{time_us:.0f}", f"{speed:.2f}"])
    return title, rows


def main() -> None:
    try:  # the tables need rich, which comes with the sim extra, not with ppc_opt's own dependencies
        from rich.console import Console
        from rich.table import Table
    except ImportError:
        raise SystemExit("python -m ppc_opt.example_correction prints its tables with rich: "
                         "pip install rich (or the project's sim extra, pip install 'ppc-opt[sim]')") from None

    console = Console(width=140)
    console.print("[bold]PPC-Opt example correction[/bold]: a dynamics-blind 16-step chunk toward an object moving "
                  f"at 5 cm/s (then 50 cm/s), corrected by ppc_opt.correct\n(dt = {DT_S * 1e3:g} ms, K = 2, H_eff = 10, "
                  "lambda = 1; qp enforces the workspace box and the 1 m/s per-axis speed bound).")
    for title, speed, obj_speed in (("policy 20 cm/s, object 5 cm/s", 0.20, 0.05),
                                    ("policy 80 cm/s, object 50 cm/s: the 1 m/s bound binds", 0.80, 0.50)):
        title, rows = scene(title, speed, obj_speed)
        table = Table(title=title)
        for col, right in (("method", False), ("alpha", True), ("K_exec", True), ("mean track err mm", True),
                           ("final track err mm", True), ("final dist to object mm", True),
                           ("active constraints", False), ("status / solver", False), ("time us", True),
                           ("max axis speed m/s", True)):
            table.add_column(col, justify="right" if right else "left")
        for r in rows:
            table.add_row(*r)
        console.print(table)
    console.print("Tracking error: distance of the executed TCP path from the plan carried along with the "
                  "target (what the SPEC §2 cost penalises).\n'bare chunk' executes the first H_eff rows "
                  "unchanged; 'closed' is the unconstrained optimum (it may exceed the speed bound), 'qp' the "
                  "constrained one.\nTimes: median of 21 warm calls on this machine.")


if __name__ == "__main__":
    main()
