"""``ptm-drake dataset --source closed-loop``: Classification LSTM training data from closed-loop runs.

Episode k runs the closed loop (systems/closed_loop.py, the LSTM predictor off:
the features are computed from the logs) on scenario ``k % len(scenarios)``
with seed ``seed + k``, and turns its logs into samples by
:func:`ptm_drake.learning.robot_motion.robot_motion_samples` (the features the
loop's predictor reads; labels from the next second: collision, replan or
neither). The directory is the same format as the planner-expansion source,
so ``ptm-drake train`` reads it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ptm_drake.learning.dataset import Dataset, save_dataset
from ptm_drake.learning.robot_motion import robot_motion_samples

__all__ = ["generate_closed_loop_dataset"]


def generate_closed_loop_dataset(out_dir, scenarios, *, episodes: int, seed: int, seq_len: int = 8,
                                 duration: float = 60.0, horizon: float = 1.0, config=None,
                                 progress: bool = True) -> Dataset:
    from tqdm import tqdm

    from ptm_drake.sensors import SensorField
    from ptm_drake.systems.closed_loop import SimulationConfig, build_closed_loop, simulate

    if episodes <= 0:
        raise ValueError("episodes must be > 0")
    base = config if config is not None else SimulationConfig()
    seqs, labels, epi, iters, runs = [], [], [], [], []
    for k in tqdm(range(episodes), desc="episodes", disable=not progress):
        scenario = scenarios[k % len(scenarios)]
        cfg = dataclasses.replace(base, seed=int(seed) + k, duration=float(duration), predictor=False)
        loop = build_closed_loop(scenario, config=cfg)
        result = simulate(loop, progress=False)
        s = loop.scenario  # in metres
        sensors = None if loop.sensors is None else SensorField(loop.sensors.positions[:, :2], loop.sensors.radii)
        x, y, t = robot_motion_samples(
            result.base_log, result.distance_log, [e.time for e in result.events], goal=s.goal, lower=s.lower,
            upper=s.upper, safe_distance=s.safe_distance, step_max=cfg.planner.limits.v_max * cfg.predictor_period,
            period=cfg.predictor_period, seq_len=seq_len, horizon=horizon, sensors=sensors)
        runs.append({"episode": k, "scenario": s.name, "seed": cfg.seed, "reached": bool(result.reached),
                     "time_to_goal": None if not result.reached else float(result.time_to_goal),
                     "replans": int(result.replans), "min_signed_distance": float(result.min_signed_distance),
                     "samples": int(len(y))})
        seqs.append(x)
        labels.append(y)
        epi.append(np.full(len(y), k))
        iters.append(np.arange(len(y)))
    manifest = {"source": "closed_loop", "seed": int(seed), "duration_s": float(duration),
                "label_horizon_s": float(horizon), "period_s": float(base.predictor_period),
                "predict_obstacles": bool(base.predict_obstacles), "episodes": runs}
    return save_dataset(out_dir, sequences=np.concatenate(seqs), labels=np.concatenate(labels),
                        episode=np.concatenate(epi), iteration=np.concatenate(iters), manifest=manifest)
