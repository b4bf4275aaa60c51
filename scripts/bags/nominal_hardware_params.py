#!/usr/bin/env python3
"""Parameter files for hardware-plant bags with only the nominal physics plus one effect.

The bags in bags/hardware/ made from config/testbed_hardware.yaml also carry the hardware
plant's baseline physics (two clamped-free modes, a compliant mesh with backlash, Stribeck
friction, amplifier lag, DAC, cogging), which no library candidate has exactly, so a diagnosis
of them rightly ends `unexplained`. The files written here switch that baseline off, as the
concealed hardware suite's "clean" testbed does (benchmarks/concealed_hardware_suite.py
CLEAN_HARDWARE: one polynomial mode, rigid mesh, no backlash, plain Coulomb friction, ideal
amplifier, no cogging), give the sensors the suite's noise (hub 0.3 mrad, tachometer 3 mrad/s,
tip 0.2 mm; no encoder quantisation) and then hide exactly one effect.

    PYTHONPATH=. python scripts/bags/nominal_hardware_params.py   # bags/hardware/nominal_*.yaml
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from concealed_hardware_suite import CLEAN_HARDWARE, NOISE  # noqa: E402
from flexlink_ros.params import dump_params, load_params  # noqa: E402

#: file stem -> (what it hides, the one effect's settings on top of the nominal physics)
EFFECTS = {
    "nominal_tilt_0.5deg": ("the motor axis tilted 0.5 deg from vertical",
                          {"hardware.tilt": round(0.5 * math.pi / 180, 7)}),
}


def write(stem: str, out_dir: Path = ROOT / "bags" / "hardware") -> Path:
    what, settings = EFFECTS[stem]
    p = load_params(ROOT / "config" / "testbed_hardware.yaml").replace(
        {**CLEAN_HARDWARE, **NOISE, "sensor.encoder_counts": 0, "sensor.seed": 0, **settings})
    path = out_dir / f"{stem}.yaml"
    dump_params(p, path, header=(
        "Concealed-effect bag parameters: the hardware plant with only the nominal model's "
        f"physics\n"
        f"and {what}. Written by scripts/bags/nominal_hardware_params.py; see bags/README.md."))
    return path


def main() -> int:
    for stem in EFFECTS:
        print(write(stem).relative_to(ROOT))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
