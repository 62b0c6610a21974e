"""How long the `imulab` command takes to start: --version, a command's --help, and the
import of a command's module (what every CLI test and operator pays first).

Prints the best of 5 wall-clock runs of each (the machine's load shows in the spread).
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

IMULAB = str(Path(sys.executable).with_name("imulab"))
RUNS = 5


def best_of(cmd: list[str]) -> float:
    times = []
    for _ in range(RUNS):
        start = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    cases = {
        "imulab --version": [IMULAB, "--version"],
        "imulab --help": [IMULAB, "--help"],
        "imulab sweep --help": [IMULAB, "sweep", "--help"],
        "imulab fit --help": [IMULAB, "fit", "--help"],
        "import imulab.commands.calibration": [
            sys.executable,
            "-c",
            "import imulab.commands.calibration",
        ],
    }
    for name, cmd in cases.items():
        print(f"{name:40s} {best_of(cmd):6.3f} s (best of {RUNS})")


if __name__ == "__main__":
    main()
