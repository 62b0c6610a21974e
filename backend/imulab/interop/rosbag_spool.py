"""The bag import's one read of the bag: each chosen message decoded once, reduced to a
fixed-size record and appended to its topic's spool file on disk, while what the import must
know of the whole topic before it writes a row is summed up as it passes (the stamps' health,
the least-squares line through them, the span).

Memory stays flat however long the bag: a spool holds at most FLUSH records in memory, and
the later steps read the spools back a chunk at a time.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np
from numpy.typing import NDArray

FLUSH = 8192  # records a spool buffers before appending them to its file


def record(width: int) -> np.dtype[np.void]:
    """A spool record: header stamp and bag time (ns since the epoch) and `width` values."""
    return np.dtype([("stamp_ns", "<i8"), ("bag_ns", "<i8"), ("v", "<f8", (width,))])


@dataclass
class TimeStats:
    """One topic's times from one clock (header stamps or bag times), summed up block by
    block: their health and the least-squares line t(index), t in s from the first."""

    count: int = 0
    first: int = 0
    last: int = 0
    nonzero: bool = False
    back: int = 0  # steps that go back
    repeats: int = 0  # steps of zero
    min_step_ns: int = 0  # the smallest positive step (0: none yet)
    mean_i: float = 0.0
    mean_t: float = 0.0
    c_it: float = 0.0  # co-moments of (index, t), merged by Chan et al.'s formula
    c_ii: float = 0.0

    def update(self, ns: NDArray[np.int64]) -> None:
        if len(ns) == 0:
            return
        if self.count == 0:
            self.first = int(ns[0])
            steps = np.diff(ns)
        else:
            steps = np.diff(ns, prepend=self.last)
        self.nonzero = self.nonzero or bool(ns.any())
        self.back += int(np.sum(steps < 0))
        self.repeats += int(np.sum(steps == 0))
        positive = steps[steps > 0]
        if len(positive):
            least = int(positive.min())
            self.min_step_ns = least if not self.min_step_ns else min(self.min_step_ns, least)
        i = np.arange(self.count, self.count + len(ns), dtype=np.float64)
        t = (ns - self.first).astype(np.float64) / 1e9
        n_a, n_b = self.count, len(ns)
        mi, mt = float(i.mean()), float(t.mean())
        c_it, c_ii = float(((i - mi) * (t - mt)).sum()), float(((i - mi) ** 2).sum())
        n = n_a + n_b
        di, dt = mi - self.mean_i, mt - self.mean_t
        self.c_it += c_it + di * dt * n_a * n_b / n
        self.c_ii += c_ii + di * di * n_a * n_b / n
        self.mean_i += di * n_b / n
        self.mean_t += dt * n_b / n
        self.count, self.last = n, int(ns[-1])

    def problem(self, strictly: bool) -> str | None:
        """None when these times can time the samples, else why not (in words)."""
        if not self.nonzero:
            return "zero"
        bad = self.back + (self.repeats if strictly else 0)
        return f"repeated or going back {bad} time(s)" if bad else None

    def line(self) -> tuple[float, float]:
        """(slope s/sample, offset s) of the least-squares line through t(index)."""
        slope = self.c_it / self.c_ii if self.c_ii > 0 else 0.0
        return slope, self.mean_t - slope * self.mean_i


@dataclass
class Spool:
    """One topic's records in a file: appended while the bag is read, then read back in
    chunks. `header` and `bag` sum up the two clocks."""

    path: Path
    width: int
    header: TimeStats = field(default_factory=TimeStats)
    bag: TimeStats = field(default_factory=TimeStats)
    _rows: list[tuple[float, ...]] = field(default_factory=list)
    _times: list[tuple[int, int]] = field(default_factory=list)
    _file: BinaryIO | None = None

    def __post_init__(self) -> None:
        self.dtype = record(self.width)
        self._file = self.path.open("wb")

    def add(self, stamp_ns: int, bag_ns: int, values: tuple[float, ...]) -> None:
        self._times.append((stamp_ns, bag_ns))
        self._rows.append(values)
        if len(self._rows) >= FLUSH:
            self.flush()

    def flush(self) -> None:
        if not self._rows or self._file is None:
            return
        block = np.empty(len(self._rows), dtype=self.dtype)
        times = np.array(self._times, dtype=np.int64)
        block["stamp_ns"], block["bag_ns"] = times[:, 0], times[:, 1]
        block["v"] = np.array(self._rows, dtype=np.float64).reshape(len(self._rows), self.width)
        block.tofile(self._file)
        self.header.update(block["stamp_ns"])
        self.bag.update(block["bag_ns"])
        self._rows.clear()
        self._times.clear()

    def close(self) -> None:
        self.flush()
        if self._file is not None:
            self._file.close()
            self._file = None

    def __len__(self) -> int:
        return self.bag.count + len(self._rows)

    def stats(self, header: bool) -> TimeStats:
        return self.header if header else self.bag

    def chunks(self, size: int) -> Iterator[NDArray[np.void]]:
        """The records in order, `size` at a time (after close)."""
        with self.path.open("rb") as f:
            while True:
                block = np.fromfile(f, dtype=self.dtype, count=size)
                if len(block) == 0:
                    return
                yield block
