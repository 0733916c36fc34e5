"""What every benchmark result records: the machine, the command and the date."""
from __future__ import annotations

import os
import platform
import sys
from datetime import date
from pathlib import Path


def machine() -> dict:
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "date": date.today().isoformat(),
            "command": " ".join(["python", Path(sys.argv[0]).as_posix()] + sys.argv[1:])}
