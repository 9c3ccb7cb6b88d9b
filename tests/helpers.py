"""Shared builders for the tests (no fixtures with hidden state)."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"
ARMS = CONFIG / "arms"
# The paper's six single-section arms (what the single-section tests run over) and the
# multi-section examples (files with ``sections:``), apart.
MULTI_SECTION_ARM_FILES = sorted(p for p in ARMS.glob("*.yaml") if "\nsections:" in p.read_text())
ARM_FILES = sorted(p for p in ARMS.glob("*.yaml") if p not in MULTI_SECTION_ARM_FILES)


def linear_muscle(bending=1e-4, shear=10.0, torsion=0.0, p_max=380e3):
    """An inline muscle: l(p) = 0.45 - 0.1 p / p_max (strictly decreasing)."""
    return {
        "name": "test_muscle",
        "stiffness": {"axial": 1.0, "shear": shear, "torsion": torsion, "bending": bending},
        "contraction": {
            "coefficients": [0.45, -0.1],
            "pressure_scale": p_max,
            "pressure_range": [0.0, p_max],
        },
    }


# Independent constructions for checking the core against (not its own code)


def hat(xi):
    """The 4x4 se(3) matrix of a twist [v, w], written out by hand."""
    v, w = xi[:3], xi[3:]
    m = np.zeros((4, 4))
    m[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    m[:3, 3] = v
    return m


def transform(R=np.eye(3), p=(0.0, 0.0, 0.0)):
    """A 4x4 homogeneous transform of rotation R and translation p [m]."""
    g = np.eye(4)
    g[:3, :3], g[:3, 3] = R, p
    return g


# mcap layout, for tests that damage bags on purpose


def summary_start(mcap: bytes) -> int:
    """Offset of the mcap summary section (from the footer): the data ends there."""
    return struct.unpack_from("<Q", mcap, len(mcap) - 37 + 9)[0]


def first_chunk(mcap: bytes) -> tuple[int, int]:
    """(start, end) offsets of the first chunk record (rosbags writes the messages there)."""
    pos = 8
    while mcap[pos] != 0x06:
        pos += 9 + struct.unpack_from("<Q", mcap, pos + 1)[0]
    return pos, pos + 9 + struct.unpack_from("<Q", mcap, pos + 1)[0]


def flushed(path: Path) -> list:
    """The messages a recorder still at work has put on disk so far (it flushes about once a
    second; read by the recovery scan, as after a kill): [(topic, log time, raw data)], or []
    before its first flush."""
    import warnings

    from cctm_model.bag import BagError, BagReader, BagWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagWarning)
        try:
            with BagReader(path) as r:
                return [(m.topic, m.timestamp, m.data) for m in r.messages()]
        except BagError:
            return []
