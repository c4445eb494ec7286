"""Frequency-weighted LQG (paper Section 5.3, Appendix B, Eqs. 34-38).

(Design functions to be completed: ``fw_lqg_design``, ``FwLqgController``.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


def _w(default, unit, description):
    return field(default=default, metadata={"unit": unit, "description": description})


@dataclass(frozen=True)
class FrequencyWeights:
    """First-order lead-lag weights F(s) = k (1 + s/a) / (1 + s/b) (caption of Figure 6).

    F1 weights the output (low-pass: a > b), F2 the wing angle (high-pass: a < b).
    """

    fw_k1: float = _w(1.0, "1", "F1 gain k")
    fw_a1: float = _w(1.0, "rad/s", "F1 zero a")
    fw_b1: float = _w(0.01, "rad/s", "F1 pole b")
    fw_k2: float = _w(1.0, "1", "F2 gain k")
    fw_a2: float = _w(0.01, "rad/s", "F2 zero a")
    fw_b2: float = _w(1.0, "rad/s", "F2 pole b")

    def validate(self) -> None:
        for name in ("fw_k1", "fw_a1", "fw_b1", "fw_k2", "fw_a2", "fw_b2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"frequency-weight parameter {name}={value!r} must be > 0")
