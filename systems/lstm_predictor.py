"""The trained Classification LSTM run on the robot's recent motion, as a LeafSystem.

The model (docs/learning.md) was trained on IRPA's *expansion steps*: a
candidate move x_near -> x_new of the planner's tree, labelled afterwards as
"on the found path" (``toward_goal``), "valid but off the path"
(``dead_end``) or "failed its collision check" (``collision``), its input
the features of the branch that led to it. This system feeds it the robot's
own trajectory instead: every ``period`` the move from the previously
sampled position to the current one is featurised as if it were an
expansion step (``ptm_drake.learning.features.expansion_features``):

    x, y, z           the current position in the unit box of the bounds (z = 0 in 2D)
    goal_distance     |p - goal| / diagonal of the bounds
    goal_progress     (|p_prev - goal| - |p - goal|) / step_max: progress made in one period
    clearance_new     (c - d_safe) / step_max, clipped to [-1, 3]: c the ``clearance`` input now
    clearance_near    (c_prev - d_safe) / step_max, clipped: the clearance one period ago
    inhibition        max(0, rho - (c - d_safe)) / rho: ONE obstacle term (the planner
                      sums over every obstacle; the robot's clearance gives only the nearest)
    sensor_coverage   1 when a sensor of ``sensors`` sees p (1 without sensors, as IRPA
                      without sensors treats every point as covered)
    step              |p - p_prev| / step_max: the distance driven in one period

The robot's history plays the part of the branch: the last ``seq_len``
rows, oldest first, zero-padded before the first sample, whose row (a
zero-length move, like the tree's root) is written by the first update.

What the output means: the classes keep their planner names, but on robot
motion they are a *transfer* of a model trained on planner expansions (random
2D maps, steps of 0.5 to 6 map units), not a validated predictor of the
robot's future: nothing labelled robot trajectories. "toward_goal" reads
"moves like the expansions that ended on IRPA's path", "collision" like
"those that failed their collision check". tests/test_lstm_predictor.py
prints what it gives on synthetic histories.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem, ValueProducer

from ptm_drake.learning.features import LABELS, N_CLASSES, N_FEATURES, expansion_features
from ptm_drake.sensors import SensorField

__all__ = ["ClassificationLstmPredictor", "RobotNextPosition"]


def _vector(name: str, value, dim: int | None = None) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.ndim != 1 or v.size not in (2, 3) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a finite vector of size 2 or 3, got {np.asarray(value).tolist()!r}")
    if dim is not None and v.size != dim:
        raise ValueError(f"{name} has size {v.size}, expected {dim} (the size of goal)")
    return v


def _number(name: str, value, *, positive: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or (positive and v <= 0):
        raise ValueError(f"{name} must be a finite number{' > 0' if positive else ''}, got {value!r}")
    return v


class ClassificationLstmPredictor(LeafSystem):
    """Classifies the robot's recent motion with the trained Classification LSTM.

    .. pydrake_system::

        name: ClassificationLstmPredictor
        input_ports:
        - position
        - clearance
        output_ports:
        - class_probabilities
        - predicted_class

    ``position`` (size dim = len(goal), 2 or 3) is the robot's position;
    ``clearance`` (size 1) its least distance to the obstacles. Both are
    sampled by a periodic discrete update every ``period`` seconds (the first
    at t = 0), which appends the features of the move since the previous
    sample to a ring buffer of the last ``seq_len`` rows (``seq_len`` from the
    model, 8 for the shipped one). Discrete state: ``sample`` (dim + 1: the
    last sampled position and clearance), ``count`` (1: updates so far) and
    ``buffer`` (seq_len * 10, row-major, oldest row first, zero rows before
    the first sample).

    ``class_probabilities`` (size 3, in ``LABELS`` order: toward_goal,
    dead_end, collision) are the model's mixture posteriors for the buffer,
    1/3 each before the first update; ``predicted_class`` (size 1) is their
    argmax, or -1 when the largest is below ``theta`` or before the first
    update. Both are functions of the state alone (no direct feedthrough);
    they share one cached model call per state change.
    """

    def __init__(self, *, model: str | Path = "pretrained", goal, lower, upper, step_max: float,
                 period: float = 0.2, theta: float = 0.9, sensors: SensorField | None = None,
                 inhibition_band: float = 1.0, safe_distance: float = 0.0):
        """``model``: "pretrained" (the shipped model) or the path stem of a saved model
        (ptm_drake.learning.io); a missing or defective file raises its ModelFileError.
        ``lower`` / ``upper``: the workspace bounds the x, y, z features are scaled by.
        ``step_max``: the length the step, progress and clearance features are divided
        by (e.g. the distance the robot covers in one period at top speed).
        ``safe_distance``: d_safe subtracted from the clearance input, so the clearance
        features measure the distance to the extended obstacle area as the planner's do."""
        super().__init__()
        self._goal = _vector("goal", goal)
        dim = self._goal.size
        self._lower, self._upper = _vector("lower", lower, dim), _vector("upper", upper, dim)
        if not np.all(self._upper > self._lower):
            raise ValueError(f"upper must exceed lower in every coordinate, got lower={self._lower.tolist()} "
                             f"upper={self._upper.tolist()}")
        step_max, period = _number("step_max", step_max, positive=True), _number("period", period, positive=True)
        inhibition_band = _number("inhibition_band", inhibition_band, positive=True)
        safe_distance, theta = _number("safe_distance", safe_distance), _number("theta", theta)
        if safe_distance < 0:
            raise ValueError(f"safe_distance must be >= 0, got {safe_distance!r}")
        if not 0.0 <= theta <= 1.0:
            raise ValueError(f"theta must be in [0, 1], got {theta!r}")
        if sensors is not None:
            if not isinstance(sensors, SensorField):
                raise ValueError(f"sensors must be a ptm_drake.sensors.SensorField or None, got {type(sensors).__name__}")
            if len(sensors) and sensors.positions.shape[1] != dim:
                raise ValueError(f"sensors are {sensors.positions.shape[1]}-dimensional, expected {dim} (the size of goal)")
        self._dim, self._step_max, self._theta = dim, float(step_max), float(theta)
        self._band, self._safe, self._sensors = float(inhibition_band), float(safe_distance), sensors

        from ptm_drake.learning.screening import load_screener  # torch is imported only here

        # Without PyTorch: one MissingDependencyError line (SimulationConfig.predictor=False runs without it).
        screener = load_screener(str(model), what="the Classification LSTM predictor (closed loop: set "
                                                  "predictor: false to run without it)")  # cached per file; ModelFileError on a bad one
        self._model = screener.model
        cfg = self._model.config
        if cfg.input_dim != N_FEATURES or cfg.n_classes != N_CLASSES:
            raise ValueError(f"model {model!s} takes {cfg.input_dim} features and {cfg.n_classes} classes; this "
                             f"system needs {N_FEATURES} and {N_CLASSES} ({', '.join(LABELS)})")
        self._seq_len = int(screener.seq_len)

        self._position = self.DeclareVectorInputPort("position", dim)
        self._clearance = self.DeclareVectorInputPort("clearance", 1)
        self._sample_index = self.DeclareDiscreteState(dim + 1)
        self._count_index = self.DeclareDiscreteState(1)
        self._buffer_index = self.DeclareDiscreteState(self._seq_len * N_FEATURES)
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=float(period), offset_sec=0.0, update=self._update)
        self._proba = self.DeclareCacheEntry(
            "class posteriors of the buffer",
            ValueProducer(allocate=lambda: AbstractValue.Make(np.full(N_CLASSES, 1.0 / N_CLASSES)),
                          calc=self._calc_proba),
            {self.xd_ticket()})
        self.DeclareVectorOutputPort("class_probabilities", N_CLASSES, self._calc_probabilities,
                                     {self._proba.ticket()})
        self.DeclareVectorOutputPort("predicted_class", 1, self._calc_class, {self._proba.ticket()})

    @property
    def seq_len(self) -> int:
        return self._seq_len

    @property
    def model(self):
        """The loaded ClassificationLSTM (shared with every system loading the same file)."""
        return self._model

    def features(self, previous, current, clearance_previous: float, clearance: float) -> np.ndarray:
        """The (10,) feature row of the move ``previous -> current`` (what the update appends)."""
        c_new = float(clearance) - self._safe
        covered = True if self._sensors is None else bool(self._sensors.covered(np.asarray(current, float))[0])
        return expansion_features(
            np.asarray(previous, float), np.asarray(current, float), self._goal, self._lower, self._upper,
            radius_near=float(clearance_previous) - self._safe, clearances_new=np.array([c_new]),
            covered=covered, step_max=self._step_max, inhibition_band=self._band)

    def buffer(self, context) -> np.ndarray:
        """The (seq_len, 10) input the model reads, oldest row first."""
        return np.asarray(context.get_discrete_state(self._buffer_index).get_value()).reshape(
            self._seq_len, N_FEATURES)

    def update_count(self, context) -> int:
        return int(context.get_discrete_state(self._count_index).GetAtIndex(0))

    def _update(self, context, discrete_state):
        p = np.asarray(self._position.Eval(context), dtype=float)
        c = float(self._clearance.Eval(context)[0])
        if not (np.all(np.isfinite(p)) and not math.isnan(c)):
            raise ValueError(f"ClassificationLstmPredictor: non-finite position {p.tolist()} or NaN clearance")
        count = self.update_count(context)
        if count == 0:
            row = self.features(p, p, c, c)  # the first sample: a zero-length move, like the tree's root
        else:
            sample = np.asarray(context.get_discrete_state(self._sample_index).get_value())
            row = self.features(sample[: self._dim], p, float(sample[self._dim]), c)
        buf = np.roll(self.buffer(context), -1, axis=0)
        buf[-1] = row
        discrete_state.get_mutable_vector(self._buffer_index).SetFromVector(buf.ravel())
        discrete_state.get_mutable_vector(self._sample_index).SetFromVector(np.append(p, c))
        discrete_state.get_mutable_vector(self._count_index).SetAtIndex(0, float(count + 1))
        return EventStatus.Succeeded()

    def _calc_proba(self, context, value):
        if self.update_count(context) == 0:
            value.set_value(np.full(N_CLASSES, 1.0 / N_CLASSES))
            return
        seq = self.buffer(context).astype(np.float32)[None]
        # One sequence of 8 x 10 gains nothing from intra-op threads, and on a
        # loaded machine torch's thread pool made each call ~100x slower
        # (345 ms instead of ~2 ms measured in the closed loop); the caller's
        # setting is restored afterwards.
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            proba = self._model.predict_proba(seq)[0]
        finally:
            torch.set_num_threads(threads)
        value.set_value(np.asarray(proba, dtype=float))

    def _calc_probabilities(self, context, output: BasicVector):
        output.SetFromVector(self._proba.Eval(context))

    def _calc_class(self, context, output: BasicVector):
        proba = self._proba.Eval(context)
        label = int(np.argmax(proba))
        if self.update_count(context) == 0 or proba[label] < self._theta:
            label = -1
        output.SetAtIndex(0, float(label))


class RobotNextPosition(LeafSystem):
    """The robot's predicted next position from the Classification LSTM's decision
    (ptm_drake.next_position: the table there), for the Markov monitor's safety curve.

    .. pydrake_system::

        name: RobotNextPosition
        input_ports:
        - base_state
        - base_reference
        - predicted_class
        output_ports:
        - predicted_position
        - source_counts

    ``base_state`` (6), ``base_reference`` (5, the planner's) and
    ``predicted_class`` (1, the ClassificationLstmPredictor's: 0, 1, 2 or -1)
    give ``predicted_position`` (2), the position ``dt`` ahead (direct
    feedthrough from all three: a pure function of them). Every ``period`` a
    discrete update counts which rule gave it: ``source_counts`` (4:
    toward_goal, dead_end, collision, fallback = the LSTM below its theta, the
    constant-velocity extrapolation), a function of the state only.
    """

    def __init__(self, *, dt: float, period: float):
        super().__init__()
        self._dt = _number("dt", dt, positive=True)
        period = _number("period", period, positive=True)
        self._state = self.DeclareVectorInputPort("base_state", 6)
        self._reference = self.DeclareVectorInputPort("base_reference", 5)
        self._class = self.DeclareVectorInputPort("predicted_class", 1)
        self._counts = self.DeclareDiscreteState(4)
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=period, offset_sec=0.0, update=self._update)
        self.DeclareVectorOutputPort("predicted_position", 2, self._calc_position,
                                     {self._state.ticket(), self._reference.ticket(), self._class.ticket()})
        self.DeclareStateOutputPort("source_counts", self._counts)

    def _predict(self, context):
        from ptm_drake.next_position import next_position

        return next_position(self._class.Eval(context)[0], self._state.Eval(context),
                             self._reference.Eval(context), self._dt)

    def _calc_position(self, context, output: BasicVector):
        output.SetFromVector(self._predict(context)[0])

    def _update(self, context, discrete_state):
        counts = np.array(context.get_discrete_state(self._counts).get_value())
        counts[self._predict(context)[1]] += 1.0
        discrete_state.get_mutable_vector(self._counts).SetFromVector(counts)
        return EventStatus.Succeeded()
