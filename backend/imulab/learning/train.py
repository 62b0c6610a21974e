"""Training the networks (torch), seeded and reproducible, with early stopping.

Routes:
- seed: the thesis's 5 × 10 tanh network on the 9 readings, angles in degrees scaled to
  [−1, 1] as MATLAB's mapminmax does;
- sincos: standardised inputs, 3 × 64 SiLU, targets (sin, cos) of each angle, so that the
  ends of a joint's range are not a cliff;
- hybrid: the geometric estimate first (calibration + inverse kinematics), then a network on
  the calibrated readings and that estimate predicts its residual;
- sklearn: scikit-learn's MLPRegressor (2 × 64 ReLU, sin/cos targets), a baseline.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from imulab import __version__
from imulab.calibration.contract import Calibration
from imulab.calibration.poses import FitError
from imulab.data.sweep_csv import SweepData
from imulab.learning.dataset import Inputs, features, split_by_pose, static_rows
from imulab.learning.geometric import geometric_angles
from imulab.learning.metrics import angle_metrics, wrap_deg
from imulab.learning.model_file import Layer, NetworkModel, TrainingSummary
from imulab.rig.config import RigConfig

Arr = NDArray[np.float64]
Arch = Literal["seed", "sincos", "hybrid", "sklearn"]
ARCHS: tuple[Arch, ...] = ("seed", "sincos", "hybrid", "sklearn")
DEFAULT_ARCH: Arch = "hybrid"
# epoch, train loss, validation loss → False to stop (cancelled)
Progress = Callable[[int, float, float], bool]


class TrainingCancelled(Exception):
    """The operator cancelled the training."""


@dataclass(frozen=True)
class TrainOptions:
    arch: Arch = DEFAULT_ARCH
    inputs: Inputs = "calibrated"
    seed: int = 0
    max_epochs: int = 2000
    patience: int = 60
    batch_size: int = 512
    device: str | None = None  # None: CUDA when present, else the CPU
    # These networks are too small to gain from more CPU threads (1.0× with 2), and torch's
    # threads spin against any other busy process: 5–9× slower with 2 on a busy 2-core host
    # (scikit-learn's BLAS threads: 2×).
    cpu_threads: int = 1


@dataclass(frozen=True)
class _Spec:
    hidden: tuple[int, ...]
    activation: Literal["tanh", "silu"]
    target: Literal["degrees", "sincos", "residual-degrees"]
    learning_rate: float


SPECS: dict[str, _Spec] = {
    "seed": _Spec((10,) * 5, "tanh", "degrees", 3e-3),
    "sincos": _Spec((64, 64, 64), "silu", "sincos", 2e-3),
    "hybrid": _Spec((64, 64), "silu", "residual-degrees", 2e-3),
}


def encode_targets(q_deg: Arr, target: str) -> Arr:
    if target == "sincos":
        r = np.radians(q_deg)
        return np.column_stack([np.sin(r[:, 0]), np.cos(r[:, 0]), np.sin(r[:, 1]), np.cos(r[:, 1])])
    return q_deg


def decode_outputs(y: Arr, target: str) -> Arr:
    if target == "sincos":
        return np.degrees(
            np.column_stack([np.arctan2(y[:, 0], y[:, 1]), np.arctan2(y[:, 2], y[:, 3])])
        )
    return y


def network_inputs(
    data: SweepData, model_inputs: Inputs, target: str, cal: Calibration | None, rig: RigConfig
) -> tuple[Arr, Arr | None]:
    """(inputs, geometric estimate or None): the hybrid adds the estimate as sin/cos."""
    x = features(data, model_inputs, cal)
    if target != "residual-degrees":
        return x, None
    assert cal is not None
    q_geo = geometric_angles(cal, data, rig)
    r = np.radians(q_geo)
    return np.hstack([x, np.sin(r), np.cos(r)]), q_geo


def predict_angles(model: NetworkModel, data: SweepData, rig: RigConfig) -> Arr:
    """(n, 2) joint angles in degrees from a model, for every row of `data`."""
    x, q_geo = network_inputs(data, model.inputs, model.target, model.calibration, rig)
    y = model.forward(x)
    if model.target == "residual-degrees":
        assert q_geo is not None
        return q_geo + y
    q = decode_outputs(y, model.target)
    lows = np.array([j.min_deg for j in rig.joints])
    return lows + np.mod(q - lows + 30.0, 360.0) - 30.0


def _scaling(x: Arr, kind: str) -> tuple[Arr, Arr]:
    if kind == "minmax":  # to [−1, 1]
        lo, hi = x.min(axis=0), x.max(axis=0)
        return (hi + lo) / 2, np.maximum((hi - lo) / 2, 1e-9)
    return x.mean(axis=0), np.maximum(x.std(axis=0), 1e-9)


@contextmanager
def _torch_cpu_threads(count: int) -> Iterator[None]:
    """torch's intra-op threads set to `count`, then the caller's put back (process-wide)."""
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _torch_fit(
    x: Arr,
    y: Arr,
    train: NDArray[np.bool_],
    val: NDArray[np.bool_],
    spec: _Spec,
    opts: TrainOptions,
    progress: Progress | None,
) -> tuple[list[Layer], int]:
    import torch

    torch.manual_seed(opts.seed)
    device = opts.device or ("cuda" if torch.cuda.is_available() else "cpu")
    act: type[torch.nn.Module] = torch.nn.Tanh if spec.activation == "tanh" else torch.nn.SiLU
    sizes = [x.shape[1], *spec.hidden, y.shape[1]]
    modules: list[torch.nn.Module] = []
    for i in range(len(sizes) - 1):
        modules.append(torch.nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            modules.append(act())
    net = torch.nn.Sequential(*modules).to(device).double()
    optimiser = torch.optim.Adam(net.parameters(), lr=spec.learning_rate)
    xt = torch.from_numpy(x[train]).to(device)
    yt = torch.from_numpy(y[train]).to(device)
    xv = torch.from_numpy(x[val]).to(device)
    yv = torch.from_numpy(y[val]).to(device)
    generator = torch.Generator(device="cpu").manual_seed(opts.seed)
    best, best_state, best_epoch = math.inf, None, 0
    for epoch in range(1, opts.max_epochs + 1):
        net.train()
        order = torch.randperm(len(xt), generator=generator).to(device)
        total = 0.0
        for start in range(0, len(xt), opts.batch_size):
            idx = order[start : start + opts.batch_size]
            optimiser.zero_grad()
            loss = torch.nn.functional.mse_loss(net(xt[idx]), yt[idx])
            loss.backward()  # type: ignore[no-untyped-call]
            optimiser.step()
            total += float(loss.detach()) * len(idx)
        net.eval()
        with torch.no_grad():
            val_loss = float(torch.nn.functional.mse_loss(net(xv), yv))
        if progress is not None and progress(epoch, total / len(xt), val_loss) is False:
            raise TrainingCancelled
        if val_loss < best * (1 - 1e-4):
            best, best_epoch = val_loss, epoch
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
        elif epoch - best_epoch >= opts.patience:
            break
    assert best_state is not None
    net.load_state_dict(best_state)
    linears = [m for m in net if isinstance(m, torch.nn.Linear)]
    layers = [
        Layer(
            weight=m.weight.detach().cpu().numpy().tolist(),
            bias=m.bias.detach().cpu().numpy().tolist(),
            activation=spec.activation if i < len(linears) - 1 else "identity",
        )
        for i, m in enumerate(linears)
    ]
    return layers, best_epoch


def _sklearn_fit(x: Arr, y: Arr, train: NDArray[np.bool_], opts: TrainOptions) -> list[Layer]:
    from sklearn.neural_network import MLPRegressor
    from threadpoolctl import threadpool_limits

    mlp = MLPRegressor(
        hidden_layer_sizes=(64, 64),
        activation="relu",
        random_state=opts.seed,
        early_stopping=True,
        max_iter=opts.max_epochs,
        n_iter_no_change=20,
    )
    with threadpool_limits(opts.cpu_threads):  # BLAS's threads: as torch's, above
        mlp.fit(x[train], y[train])
    n = len(mlp.coefs_)
    return [
        Layer(weight=W.T.tolist(), bias=b.tolist(), activation="relu" if i < n - 1 else "identity")
        for i, (W, b) in enumerate(zip(mlp.coefs_, mlp.intercepts_, strict=True))
    ]


def train(
    sweep: SweepData,
    rig: RigConfig,
    opts: TrainOptions,
    cal: Calibration | None = None,
    progress: Progress | None = None,
) -> NetworkModel:
    """Train one route on a sweep's static samples; metrics on held-out poses included."""
    if opts.arch not in ARCHS:
        raise FitError(f"unknown architecture {opts.arch!r}; available: {', '.join(ARCHS)}")
    inputs: Inputs = "calibrated" if opts.arch == "hybrid" else opts.inputs
    if inputs == "calibrated" and cal is None:
        raise FitError(
            f"the {opts.arch} route with calibrated inputs needs a calibration "
            "(default_calibration() fits one from the training sweep)"
        )
    data = static_rows(sweep)
    split = split_by_pose(data, opts.seed)
    spec = SPECS.get(opts.arch, _Spec((64, 64), "silu", "sincos", 0.0))
    x, q_geo = network_inputs(data, inputs, spec.target, cal, rig)
    if spec.target == "residual-degrees":
        assert q_geo is not None
        y = wrap_deg(data.q_deg - q_geo)
    else:
        y = encode_targets(data.q_deg, spec.target)
    in_off, in_scale = _scaling(x[split.train], "minmax" if opts.arch == "seed" else "standard")
    if spec.target == "degrees" or spec.target == "residual-degrees":
        out_off, out_scale = _scaling(
            y[split.train], "minmax" if opts.arch == "seed" else "standard"
        )
    else:
        out_off, out_scale = np.zeros(y.shape[1]), np.ones(y.shape[1])
    xs, ys = (x - in_off) / in_scale, (y - out_off) / out_scale
    started = time.perf_counter()
    if opts.arch == "sklearn":
        layers, epochs = _sklearn_fit(xs, ys, split.train, opts), 0
    else:
        with _torch_cpu_threads(opts.cpu_threads):
            layers, epochs = _torch_fit(xs, ys, split.train, split.validation, spec, opts, progress)
    model = NetworkModel(
        arch=opts.arch,
        inputs=inputs,
        target=spec.target,
        input_offset=in_off.tolist(),
        input_scale=in_scale.tolist(),
        output_offset=out_off.tolist(),
        output_scale=out_scale.tolist(),
        layers=layers,
        calibration=None
        if cal is None or (inputs == "raw" and spec.target != "residual-degrees")
        else cal,
    )
    q_pred = predict_angles(model, data, rig)
    metrics = {
        part: angle_metrics(q_pred[mask], data.q_deg[mask], rig)
        for part, mask in (
            ("train", split.train),
            ("validation", split.validation),
            ("test", split.test),
        )
    }
    training = TrainingSummary(
        seed=opts.seed,
        epochs_to_best=epochs,
        poses=len(np.unique(data.pose)),
        seconds=time.perf_counter() - started,
        split="by pose: 70 % train, 15 % validation, 15 % test",
    )
    return model.model_copy(
        update={
            "software": f"imulab {__version__}",
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "training": training,
            "metrics": metrics,
        }
    )


def default_calibration(sweep: SweepData, rig: RigConfig, device: str | None = None) -> Calibration:
    """The calibration a route needs when none is given: the full method on the training
    sweep itself (the geometric route's own answer, as the hybrid starts from it)."""
    from imulab.calibration.fit import fit

    return fit([sweep], "full", rig=rig, device=device)


def cancel_flag() -> tuple[threading.Event, Progress]:
    """An event to set from another thread, and a progress hook that honours it."""
    event = threading.Event()
    return event, lambda epoch, train_loss, val_loss: not event.is_set()
