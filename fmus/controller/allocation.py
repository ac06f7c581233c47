"""Quad-rotor control allocation and saturation management, section 3.3, eqs (14)-(16).

Allocation matrix, inverse of eq (15). The printed matrix has the lever arms swapped (x_p in the
roll row, y_p in the pitch row) and the same sign for every torque coefficient c_i; with those the
roll/pitch rows contradict eq (10) and, for equal rotors, the yaw row is proportional to the thrust
row, so the matrix is singular (erratum 9). The consistent matrix follows eq (10) and the spin
directions of ``RotorLayout``:

    rows: F_Tz = sum b_i W_i;  M_x = y_p (-b1 W1 + b2 W2 + b3 W3 - b4 W4);
          M_y = x_p (b1 W1 - b2 W2 + b3 W3 - b4 W4);  M_z = sum(-spin_i c_i W_i),  W_i = Omega_i^2.

``literal=True`` builds the printed matrix (pseudo-inverse where it is singular).

Saturation management, Fig. 7: three cases on the allocated Omega_i^2 against [W_min, W_max]:
1. some below W_min, none above W_max: scale by K_u of eq (16) so the largest reaches W_max;
2. some above W_max, none below W_min: scale by K_d so the smallest reaches W_min, then K_u if any
   fell below W_min (as printed, K_d > 1 when the collective thrust is large: it enlarges the
   moment, although the text says "scaled down");
3. both: apply the case whose limit is exceeded the most (violations measured in Omega^2).
The printed K_d is negative when the smallest rotor's share of the collective thrust is above
W_min while its share of the moment is negative (small thrust, roll and pitch together): it would
reverse the moment, so such a case takes K_u instead.
With F_Tz,d = 0 the b-weighted Omega_i^2 sum to zero, so some are always negative and K_u, as
printed, enlarges the moment until one diagonal pair sits at Omega_max (erratum 10); scaling cannot
make a negative Omega^2 positive, so a final clip to [Omega_min, Omega_max] follows. The project
default is this printed rule ("scaled"); ``mode="offset"`` is the moment-preserving reading (raise
the collective thrust until the smallest rotor reaches Omega_min, then scale the moment down if the
largest exceeds Omega_max). tests/test_allocation.py and docs/results.md compare the two.
"""

from __future__ import annotations

import numpy as np

MODES = ("scaled", "offset")


def effectiveness_matrix(b: np.ndarray, c: np.ndarray, x_p: float, y_p: float,
                         spins: tuple[float, ...], literal: bool = False) -> np.ndarray:
    """The 4x4 matrix of eq (15) before inversion: (F_Tz, M_x, M_y, M_z) = E Omega^2."""
    b = np.asarray(b, float)
    c = np.asarray(c, float)
    roll_arm, pitch_arm = (x_p, y_p) if literal else (y_p, x_p)
    yaw = c if literal else -np.asarray(spins, float) * c
    return np.array([
        b,
        roll_arm * np.array([-b[0], b[1], b[2], -b[3]]),
        pitch_arm * np.array([b[0], -b[1], b[2], -b[3]]),
        yaw,
    ])


def allocation_matrix(E: np.ndarray, literal: bool = False) -> np.ndarray:
    """B_Q = E^-1. The consistent matrix has orthogonal rows for equal rotors and is always
    invertible; the literal one is (near) singular, so it gets a pseudo-inverse when its
    condition number says so."""
    if literal and np.linalg.cond(E) >= 1e12:
        return np.linalg.pinv(E)
    return np.linalg.inv(E)


def _scale_to(B: np.ndarray, thrust: float, moment: np.ndarray, row: int,
              target: float) -> float:
    """Gain of eq (16): K = (target - B[row,0] F) / (B[row,1:] . M_d)."""
    denom = float(B[row, 1:] @ moment)
    if abs(denom) < 1e-300:
        return 1.0
    return (target - B[row, 0] * thrust) / denom


def saturate(B: np.ndarray, thrust: float, moment: np.ndarray, w_min: float, w_max: float,
             mode: str = "scaled") -> tuple[np.ndarray, int]:
    """Omega_i^2 within limits and the case handled (0 none, 1, 2, 3).

    ``w_min``/``w_max`` are Omega_min^2 and Omega_max^2 (rad^2/s^2).
    """
    moment = np.asarray(moment, float)
    w = B @ np.concatenate([[thrust], moment])
    low, high = bool(np.any(w < w_min)), bool(np.any(w > w_max))
    case = 0
    if low and high:
        case = 3
        use_up = (w.max() - w_max) >= (w_min - w.min())
    else:
        case = 1 if low else 2 if high else 0
        use_up = high
    if case:
        if mode == "offset":
            w = _offset(B, thrust, moment, w_min, w_max)
        elif mode == "scaled":
            k = _scale_to(B, thrust, moment, int(np.argmin(w)), w_min) if use_up else 0.0
            if use_up and k > 0.0:  # case 2 (or 3 towards it): K_d, then K_u if needed
                moment = k * moment
                w = B @ np.concatenate([[thrust], moment])
                # K_d put the smallest exactly on W_min; only a rotor clearly below it calls
                # for K_u (without the tolerance, rounding in the last bit decides)
                if np.any(w < w_min * (1.0 - 1e-9)):
                    k = _scale_to(B, thrust, moment, int(np.argmax(w)), w_max)
                    w = B @ np.concatenate([[thrust], k * moment])
            else:  # case 1 (or 3 towards it), or a K_d that would reverse M_d: K_u, eq (16)
                k = _scale_to(B, thrust, moment, int(np.argmax(w)), w_max)
                w = B @ np.concatenate([[thrust], k * moment])
        else:
            raise ValueError(f"unknown saturation mode {mode!r}; expected one of {MODES}")
    return np.clip(w, w_min, w_max), case


def _offset(B: np.ndarray, thrust: float, moment: np.ndarray, w_min: float,
            w_max: float) -> np.ndarray:
    """Moment-preserving reading: add collective thrust so min(W) = W_min, then shrink M_d."""
    w_f = B[:, 0]  # Omega^2 per newton of collective thrust (positive)
    w_m = B[:, 1:] @ moment
    f_needed = np.max((w_min - w_m) / w_f)
    f = max(thrust, float(f_needed))
    w = w_f * f + w_m
    if w.max() <= w_max:
        return w

    def peak(scale: float) -> tuple[float, np.ndarray]:
        f_s = max(thrust, float(np.max((w_min - scale * w_m) / w_f)))
        w_s = w_f * f_s + scale * w_m
        return float(w_s.max()), w_s

    lo, hi = 0.0, 1.0  # largest moment scale whose allocation fits below W_max (bisection)
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if peak(mid)[0] <= w_max:
            lo = mid
        else:
            hi = mid
    return peak(lo)[1]


def delivered(E: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(F_Tz, M_x, M_y, M_z) that Omega_i^2 = w produce under the effectiveness matrix E."""
    return E @ np.asarray(w, float)
