"""The model file: a versioned JSON holding the network's layers, its input scaling, its
target encoding and, for calibrated inputs, the calibration it was trained behind.

Predicting needs numpy only (the same arithmetic as the C export).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, ValidationError, field_serializer

from imulab.calibration.contract import Calibration
from imulab.learning.metrics import AngleMetrics
from imulab.versioned_json import parse_versioned

Arr = NDArray[np.float64]
Activation = Literal["tanh", "silu", "relu", "identity"]
MODEL_FORMAT = "imulab-model"
MODEL_VERSION = 1


class ModelError(ValueError):
    """A model file that is not one this imulab can use."""


class Layer(BaseModel):
    model_config = ConfigDict(extra="forbid")
    weight: list[list[float]]  # (out, in)
    bias: list[float]
    activation: Activation


class TrainingSummary(BaseModel):
    """How the network was trained (model files carry it; other fields kept as they are)."""

    model_config = ConfigDict(extra="allow")

    seed: int
    epochs_to_best: int  # 0 for scikit-learn's
    poses: int
    seconds: float
    split: str


class NetworkModel(BaseModel):
    """A trained network and everything needed to use it."""

    model_config = ConfigDict(extra="allow")

    format: Literal["imulab-model"] = "imulab-model"
    version: Literal[1] = 1
    arch: str
    inputs: Literal["raw", "calibrated"]
    # "degrees": outputs are (q1, q2) scaled; "sincos": (sin q1, cos q1, sin q2, cos q2);
    # "residual-sincos": as sincos, of the correction added to the geometric estimate.
    target: Literal["degrees", "sincos", "residual-degrees"]
    input_offset: list[float]
    input_scale: list[float]
    output_offset: list[float]
    output_scale: list[float]
    layers: list[Layer]
    calibration: Calibration | None = None  # the one its inputs are calibrated by
    software: str | None = None
    created: str | None = None  # UTC, ISO 8601
    training: TrainingSummary | None = None
    # per part of the sweep (train, validation, test) and any sweep it was evaluated on
    metrics: dict[str, AngleMetrics] | None = None

    def forward(self, x: Arr) -> Arr:
        """Network outputs (unscaled) for inputs of shape (n, features)."""
        h = (np.asarray(x, dtype=float) - self.input_offset) / self.input_scale
        for layer in self.layers:
            h = h @ np.asarray(layer.weight).T + layer.bias
            if layer.activation == "tanh":
                h = np.tanh(h)
            elif layer.activation == "silu":
                h = h * 0.5 * (1 + np.tanh(h / 2))  # x·sigmoid(x), without overflow
            elif layer.activation == "relu":
                h = np.maximum(h, 0)
        return h * np.asarray(self.output_scale) + self.output_offset

    @field_serializer("calibration")
    def _as_the_contract(self, cal: Calibration | None) -> dict[str, Any] | None:
        """The calibration JSON itself (contract 2: fields without a value left out)."""
        return None if cal is None else cal.model_dump(mode="json", exclude_none=True)


def parse_model(text: str, source: str = "model") -> NetworkModel:
    raw = parse_versioned(
        text,
        source,
        format_name=MODEL_FORMAT,
        version=MODEL_VERSION,
        noun="model",
        error=ModelError,
        when_old=": train it again",
    )
    try:
        return NetworkModel.model_validate(raw)
    except ValidationError as exc:
        raise ModelError(f"{source} is not a valid model: {exc}") from exc


def load_model(path: str | Path) -> NetworkModel:
    try:
        return parse_model(Path(path).read_text(), str(path))
    except OSError as exc:
        raise ModelError(f"cannot read model {path}: {exc.strerror}") from exc
