"""Event trigger with zero-order hold, shared by every law ((14)-(16) and the baselines).

At each sample the ideal control is compared with the control held since the last event:
`e = held - ideal`. An event fires when `|e| > threshold` (strictly, as in (16); `inclusive=True`
gives `>=`, Algorithm 27's form), or at the very first sample; on an event the held value becomes the
ideal one. Between events the applied control is exactly the held one.
"""

from __future__ import annotations

import numpy as np

from etasmc_sitl.laws.power import vnorm


def zoh_trigger(held: np.ndarray, ideal: np.ndarray, threshold: np.ndarray | float, started: np.ndarray,
                *, inclusive: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Returns (applied, event, e_norm) for controls of shape (..., N, n), `started` of shape (..., N).

    e_norm is |held - ideal| before the event is taken (the quantity compared with the threshold).
    """
    e_norm = vnorm(held - ideal)
    over = e_norm >= threshold if inclusive else e_norm > threshold
    event = over | ~started
    applied = np.where(event[..., None], ideal, held)
    return applied, event, e_norm
