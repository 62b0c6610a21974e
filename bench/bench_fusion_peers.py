"""BROAD beside VQF and xio Fusion: total, heading and inclination RMSE per group, one parameter
set for every trial (each filter's defaults), and imulab's σ coverage and speed.

    python bench/bench_fusion_peers.py --data DIR [--cache DIR] [--markdown]

DIR holds BROAD's trial files (`data_hdf5/*.hdf5`, or `data_mat/*.mat` for the trials whose
hdf5 the repository lacks, and `trials.json`), e.g. from `git cat-file` of dlaidig/broad; the
default is ../shared/data/broad (three trials). Needs the dev extras (vqf, imufusion, h5py).
Peers' outputs are cached under --cache so that re-runs score imulab alone.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from imulab.fusion.broad import BroadTrial, errors_deg, load_trial, rmse_deg
from imulab.fusion.robust import G_MPS2, RobustFilter

GROUPS = {  # the table's rows: BROAD's groups, the undisturbed ones split by motion
    "undisturbed rotation": ("undisturbed", "rotation"),
    "undisturbed translation": ("undisturbed", "translation"),
    "undisturbed combined": ("undisturbed", "combined"),
    "tapping": ("tapping",),
    "vibration": ("vibration",),
    "stationary magnet": ("stationary_magnet",),
    "attached magnet": ("attached_magnet",),
}
FILTERS = ("imulab", "vqf", "imufusion")


def trial_files(data: Path) -> list[Path]:
    """One file per trial, hdf5 where there is one."""
    by_name: dict[str, Path] = {}
    for path in sorted(data.glob("*.mat")) + sorted(data.glob("*.hdf5")):
        if path.stat().st_size > 0:
            by_name[path.stem] = path
    return [by_name[k] for k in sorted(by_name)]


def run_imulab(trial: BroadTrial) -> tuple[np.ndarray, np.ndarray, float]:
    n = len(trial.acc_mps2)
    dt = np.full(n, 1.0 / trial.rate_hz)
    filt = RobustFilter()
    t0 = time.process_time()  # CPU time: the shared machine's load does not count
    track = filt.run(np.degrees(trial.gyr_rad_s), trial.acc_mps2 / G_MPS2, trial.mag_uT, dt)
    us = (time.process_time() - t0) / n * 1e6
    return track.q, track.sigma_deg[:, 0], us


def run_vqf(trial: BroadTrial) -> np.ndarray:
    from vqf import VQF

    v = VQF(1.0 / trial.rate_hz)
    out = v.updateBatch(trial.gyr_rad_s, trial.acc_mps2, trial.mag_uT)
    return np.asarray(out["quat9D"])


def run_imufusion(trial: BroadTrial) -> np.ndarray:
    import imufusion

    ahrs = imufusion.Ahrs()
    settings = imufusion.AhrsSettings()
    settings.convention = imufusion.CONVENTION_ENU  # the 1.3.3 constructor ignores it
    settings.sample_rate = trial.rate_hz
    ahrs.set_settings(settings)
    ahrs.set_sample_period(1.0 / trial.rate_hz)
    gyr, acc = np.degrees(trial.gyr_rad_s), trial.acc_mps2 / G_MPS2
    q = np.empty((len(gyr), 4))
    for i in range(len(gyr)):
        ahrs.update(gyr[i], acc[i], trial.mag_uT[i])
        q[i] = ahrs.get_quaternion()
    return q


def peer(name: str, trial: BroadTrial, cache: Path | None) -> np.ndarray:
    path = cache / f"{trial.name}.{name}.npy" if cache else None
    if path is not None and path.exists():
        return np.load(path)
    q = run_vqf(trial) if name == "vqf" else run_imufusion(trial)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(path, q)
    return q


def main() -> None:
    here = Path(__file__).resolve().parents[1]
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=here.parent / "shared/data/broad")
    parser.add_argument("--cache", type=Path, default=None)
    parser.add_argument("--markdown", action="store_true")
    args = parser.parse_args()
    groups_of = {
        name: set(t["groups"])
        for name, t in json.loads((args.data / "trials.json").read_text())["trials"].items()
    }
    results: dict[str, dict[str, dict[str, float]]] = {}
    ratios, speeds = [], []
    for path in trial_files(args.data):
        trial = load_trial(path)
        q, sigma, us = run_imulab(trial)
        speeds.append(us)
        total = errors_deg(q, trial.opt_quat)[0]
        scored = trial.movement & np.isfinite(total)
        ratios.append(total[scored] / sigma[scored])
        results[trial.name] = {"imulab": rmse_deg(q, trial)}
        for name in FILTERS[1:]:
            results[trial.name][name] = rmse_deg(peer(name, trial, args.cache), trial)
        r = results[trial.name]
        print(
            f"{trial.name:45s} "
            + "  ".join(f"{k} {r[k]['total']:6.2f}°" for k in FILTERS)
            + f"  err/σ RMS {np.sqrt(np.mean(ratios[-1] ** 2)):.2f}",
            flush=True,
        )
    rows = []
    for label, needs in [*GROUPS.items(), ("**all**", ("all_trials",))]:
        names = [n for n in results if set(needs) <= groups_of.get(n, set())]
        if not names:
            continue
        cells = []
        for f in FILTERS:
            parts = [np.mean([results[n][f][k] for n in names]) for k in ("total", "heading")]
            incl = np.mean([results[n][f]["inclination"] for n in names])
            cells.append(f"{parts[0]:.2f}° ({parts[1]:.2f}° / {incl:.2f}°)")
        ratio = np.mean([results[n]["imulab"]["total"] for n in names]) / np.mean(
            [results[n]["vqf"]["total"] for n in names]
        )
        rows.append(f"| {label} ({len(names)}) | " + " | ".join(cells) + f" | {ratio:.2f} |")
    print("\n| group (trials) | imulab | VQF 9D | xio Fusion | imulab / VQF |")
    print("|---|---|---|---|---|")
    print("\n".join(rows))
    all_ratios = np.concatenate(ratios)
    print(
        f"\ncells: total (heading / inclination) RMSE over `movement`, averaged over the trials."
        f"\nimulab err/σ RMS over all movement samples: {np.sqrt(np.mean(all_ratios**2)):.2f} "
        f"(per trial {min(np.sqrt(np.mean(r**2)) for r in ratios):.2f}"
        f"–{max(np.sqrt(np.mean(r**2)) for r in ratios):.2f}); "
        f"speed {np.median(speeds):.2f} µs a sample (CPU time, median over trials, compiled loop)"
    )


if __name__ == "__main__":
    main()
