"""Radio link models of limited communication (``Scenario.radio``; docs/sensing.md).

Which pairs of robots can exchange maps at a step: the links of ``core.knowledge``'s merges.

- ``"disk"`` (the default, as before): robots at most ``comm_range`` apart.
- ``"line_of_sight"``: at most ``comm_range`` apart, and the segment between them crosses no wall
  (``core.line_of_sight.walls_crossed``: no blocked cell but the robots' own touches it).
- ``"multiwall"``: at most ``comm_range`` apart, and the received power of the multi-wall model
  (COST 231's, as Motley and Keenan's with one wall type) clears the sensitivity:

      P_rx = P_tx - L_fs(d, f) - n_w L_w >= S,   L_fs = 20 log10(4 pi max(d, 1 m) f / c)

  with ``n_w`` the walls the segment crosses (a wall three cells thick counts once) and L_fs the
  free-space (Friis) loss, held at its 1 m value closer than 1 m (the far field's reference
  distance). ``comm_range`` stays an upper bound on every model; set it large to let the power
  alone decide.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mrcov_env.core.line_of_sight import walls_crossed

RADIO_DISK, RADIO_LINE_OF_SIGHT, RADIO_MULTIWALL = 0, 1, 2
RADIO_MODELS = {"disk": RADIO_DISK, "line_of_sight": RADIO_LINE_OF_SIGHT,
                "multiwall": RADIO_MULTIWALL}  # fmt: skip
SPEED_OF_LIGHT = 299_792_458.0  # m/s
_NO_LIMIT = 1 << 62


@njit(cache=True, nogil=True)
def free_space_loss_db(d, frequency_hz):
    """Friis free-space path loss in dB at ``d`` metres (at least 1 m) and ``frequency_hz``."""
    return 20.0 * math.log10(4.0 * math.pi * max(d, 1.0) * frequency_hz / SPEED_OF_LIGHT)


@njit(cache=True, nogil=True)
def received_power_dbm(d, walls, tx_power_dbm, frequency_hz, wall_loss_db):
    """The multi-wall model's received power in dBm at ``d`` metres through ``walls`` walls."""
    return tx_power_dbm - free_space_loss_db(d, frequency_hz) - walls * wall_loss_db


@njit(cache=True, nogil=True)
def links(positions, model, range2, obstacle, pad, tx_power_dbm, frequency_hz, wall_loss_db,
          sensitivity_dbm):  # fmt: skip
    """Bool (N, N), symmetric, False on the diagonal: the pairs whose link is up under ``model``
    (``RADIO_*``). ``obstacle`` and ``pad``: the world's padded obstacle plane, as
    ``core.line_of_sight.sees`` reads it."""
    n = positions.shape[0]
    out = np.zeros((n, n), np.bool_)
    for i in range(n):
        for j in range(i + 1, n):
            dx = positions[i, 0] - positions[j, 0]
            dy = positions[i, 1] - positions[j, 1]
            d2 = dx * dx + dy * dy
            if d2 > range2:
                continue
            up = True
            if model == RADIO_LINE_OF_SIGHT:
                up = walls_crossed(obstacle, pad, positions[i, 0], positions[i, 1],
                                   positions[j, 0], positions[j, 1], 1) == 0  # fmt: skip
            elif model == RADIO_MULTIWALL:
                walls = walls_crossed(obstacle, pad, positions[i, 0], positions[i, 1],
                                      positions[j, 0], positions[j, 1], _NO_LIMIT)  # fmt: skip
                power = received_power_dbm(math.sqrt(d2), walls, tx_power_dbm, frequency_hz,
                                           wall_loss_db)  # fmt: skip
                up = power >= sensitivity_dbm
            if up:
                out[i, j] = out[j, i] = True
    return out
