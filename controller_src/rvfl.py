"""Random vector functional link (RVFL) networks with fixed random input weights (paper Eq. 17).

    y_hat = W^T Phi(x),   Phi_j(x) = S(d_j0 + sum_i d_ji x_i),   S(z) = 2/(1 + exp(-beta z)) - 1

S is the bipolar sigmoid (= tanh(beta z / 2)). The input weights d are drawn once, uniform on
[-range, range], from Python's own Mersenne Twister seeded with ``seed`` (no NumPy, identical on every
platform); only the output weights W adapt (Eqs. 29, 30). No direct input-output links.
"""

from __future__ import annotations

import math
import random

__all__ = ["input_weights", "scaled_rows", "hidden_layer", "hidden_layer4"]


def input_weights(
    n_inputs: int, n_hidden: int, seed: int, weight_range: float, stream: int
) -> tuple[tuple[float, ...], ...]:
    """Fixed input weights, one row (d_j0, d_j1, ..., d_jn) per hidden neuron.

    ``stream`` separates the networks drawn from one seed (0: tangential, 1: normal).
    """
    rng = random.Random(f"robocosim-rvfl:{seed}:{stream}")
    return tuple(
        tuple(rng.uniform(-weight_range, weight_range) for _ in range(n_inputs + 1))
        for _ in range(n_hidden)
    )


def scaled_rows(rows, half_beta: float, merge: tuple[tuple[int, int], ...] = ()):
    """Rows multiplied by beta/2 (so Phi = tanh(row . [1; x])), with input pairs merged.

    ``merge`` lists (i, k) pairs of inputs that are always equal (x_i = x_k, 1-based): their weights
    are added into column i and column k is dropped. This changes nothing but the rounding.
    """
    out = []
    for row in rows:
        r = [half_beta * d for d in row]
        for i, k in merge:
            r[i] += r[k]
        drop = {k for _, k in merge}
        out.append(tuple(v for j, v in enumerate(r) if j not in drop))
    return tuple(out)


def hidden_layer(rows, x) -> list[float]:
    """Phi(x) for pre-scaled rows (``scaled_rows``) and a 6-element input ``x``."""
    x1, x2, x3, x4, x5, x6 = x
    return [
        math.tanh(d0 + d1 * x1 + d2 * x2 + d3 * x3 + d4 * x4 + d5 * x5 + d6 * x6)
        for d0, d1, d2, d3, d4, d5, d6 in rows
    ]


def hidden_layer4(rows, x1: float, x2: float, x3: float, x4: float) -> list[float]:
    """Phi(x) for pre-scaled rows with four inputs."""
    return [math.tanh(d0 + d1 * x1 + d2 * x2 + d3 * x3 + d4 * x4) for d0, d1, d2, d3, d4 in rows]
