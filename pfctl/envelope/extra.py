"""The one place where a further bounded force enters the envelope's thrust bound
(docs/theory.md sec. 6.10.11): ``_Model.tau_extra`` [N, N, N m] per body axis, turned into a
per-thruster bound that every node and interval bound adds. No I/O."""

from __future__ import annotations

import numpy as np


def extra_force(m) -> np.ndarray:
    """``sup |T^+ tau_b|_i`` over ``|tau_b,j| <= tau_extra_j``: ``|T^+| tau_extra`` (nt,) [N]."""
    return np.abs(m.T_pinv) @ np.asarray(m.tau_extra, float)
