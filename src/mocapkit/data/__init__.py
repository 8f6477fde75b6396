"""Sample captures shipped with mocapkit: one subject's static calibration trial and walk.

The BTKData Plug-in Gait pair PiG_Calibration-FlatFoot-Full / PiG_Motion-FlatFoot-Full
(subject BELT_C, 35 markers, 100 Hz), trimmed to its marker trajectories; BSD-3-Clause-style
licence of the Biomechanical ToolKit (``LICENSE-BTKData.txt``, ``README.md`` beside these
files). ``mocapkit demo`` cleans the walk with a template built from the static trial.

>>> import mocapkit.io, mocapkit.data
>>> walk = mocapkit.io.read(mocapkit.data.sample()["motion"])
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["files", "sample"]

_HERE = Path(__file__).resolve().parent
_SAMPLE = {"static": "PiG_Calibration-FlatFoot-Full.c3d", "motion": "PiG_Motion-FlatFoot-Full.c3d"}


def sample() -> dict[str, Path]:
    """Paths of the sample subject's trials: ``static`` (calibration, 94 frames) and
    ``motion`` (walk, 315 frames), C3D with the 35 Plug-in Gait markers."""
    return {key: _HERE / name for key, name in _SAMPLE.items()}


def files() -> list[Path]:
    """Every file shipped in :mod:`mocapkit.data` (captures, licence, README), sorted."""
    return sorted(
        p
        for p in _HERE.iterdir()
        if p.is_file() and p.suffix != ".py" and not p.name.startswith(".")
    )
