"""Several sweeps as one data set: which of their mounts are one physical mounting.

A sweep's `mount` column is the rig's mount (its nominal rotation: flat, a quarter turn…);
a *mounting* is one time the IMU was fixed to the box. Two sweeps of mount 0 share a
mounting when nobody touched the IMU in between: the fit then gives them one rotation. The
optional extra `mounting` column of the sweep CSV (or a run's stored mountings) names each
row's mounting; rows without one are taken as a mounting of their own file.

The policy: "auto" joins the mounts whose mounting ids agree and keeps the rest apart;
"same" joins every file's mount m into one mounting (the IMU was never remounted); "new"
keeps every file's mounts apart (each file remounted it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from imulab.data.sweep_csv import SweepData, concat

MountPolicy = Literal["auto", "same", "new"]
MOUNT_POLICIES: tuple[MountPolicy, ...] = ("auto", "same", "new")


@dataclass(frozen=True)
class Joined:
    """The sweeps as one: `data.mount` numbers the physical mountings; `nominal[j]` is
    mounting j's rig mount (its nominal rotation); `notes` say what was joined. The first
    mounting of rig mount m keeps the number m; a further one gets a number from
    `first_extra` on."""

    data: SweepData
    nominal: dict[int, int]
    notes: list[str]


def _key(file_no: int, row_mounting: str, mount: int, policy: MountPolicy) -> str:
    if policy == "same":
        return f"mount {mount}"
    if policy == "new" or not row_mounting:
        return f"file {file_no} mount {mount}"
    return f"mounting {row_mounting} mount {mount}"


def join_sweeps(
    sweeps: Sequence[SweepData], policy: MountPolicy = "auto", first_extra: int | None = None
) -> Joined:
    """The sweeps as one data set, their mounts joined into mountings by `policy`; a rig
    mount's second mounting is numbered from `first_extra` on (default: after the highest
    mount in the files; a fit passes its rig's number of mounts)."""
    if policy not in MOUNT_POLICIES:
        raise ValueError(f"mount policy {policy!r}: one of {', '.join(MOUNT_POLICIES)}")
    highest = max(int(s.mount.max()) for s in sweeps if len(s))
    extra = max(first_extra if first_extra is not None else 0, highest + 1)
    keys: dict[str, int] = {}
    nominal: dict[int, int] = {}
    members: dict[int, list[str]] = {}
    next_mount: list[str] = []
    renumbered: list[SweepData] = []
    for file_no, s in enumerate(sweeps):
        labels = s.mounting if s.mounting is not None else np.full(len(s), "", dtype=str)
        mounting = np.empty(len(s), dtype=np.int64)
        pairs = sorted(set(zip(s.mount.tolist(), labels.tolist(), strict=True)))
        for mount, label in pairs:
            key = _key(file_no, label, mount, policy)
            if key not in keys:
                target = mount
                unused = [m for m in range(first_extra or 0) if m not in nominal.values()]
                if mount in nominal.values() and not label and policy != "same" and unused:
                    # a later file naming no mounting: its mount is the next physical mount
                    # of the rig (record the flat mount first, then the quarter-turned one)
                    target = unused[0]
                    next_mount.append(f"{s.source} mount {mount} as rig mount {target}")
                first = target not in nominal.values()
                keys[key] = target if first else extra
                extra += 0 if first else 1
                nominal[keys[key]] = target
            j = keys[key]
            members.setdefault(j, []).append(f"{s.source} mount {mount}")
            mounting[(s.mount == mount) & (labels == label)] = j
        renumbered.append(replace(s, mount=mounting))
    data = _concat_keeping_mounts(renumbered)
    notes: list[str] = []
    if len(sweeps) > 1:
        why = {
            "same": "--same-mounts",
            "auto": "their mounting names agree: the IMU stayed put",
            "new": "",
        }[policy]
        for where in members.values():
            if len(where) > 1:
                notes.append(f"joined as one mounting ({why}): {', '.join(where)}")
        apart_why = {
            "new": "--new-mounts",
            "auto": "the sweeps name different mountings, or none: the IMU was remounted in "
            "between; --same-mounts joins them",
            "same": "",
        }[policy]
        if next_mount:
            notes.append(
                "files naming no mounting, each the next physical mount: " + ", ".join(next_mount)
            )
        counts = list(nominal.values())
        for m in sorted({m for m in counts if counts.count(m) > 1}):
            files = [", ".join(members[j]) for j, n in sorted(nominal.items()) if n == m]
            notes.append(
                f"mount {m} kept apart as {len(files)} mountings ({apart_why}): {'; '.join(files)}"
            )
    return Joined(data, nominal, notes)


def _concat_keeping_mounts(sweeps: Sequence[SweepData]) -> SweepData:
    """concat() renumbers each file's mounts after the last; here they are numbered
    already, so undo its offsets by concatenating with every mount shifted back."""
    if len(sweeps) == 1:
        return sweeps[0]
    joined = concat(sweeps)
    mount = np.concatenate([s.mount for s in sweeps])
    labels = [s.mounting if s.mounting is not None else np.full(len(s), "") for s in sweeps]
    return replace(joined, mount=mount, mounting=np.concatenate(labels).astype(str))
