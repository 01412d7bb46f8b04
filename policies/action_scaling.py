"""SB3's action rescaling on the unit box [-1, 1], in fewer numpy operations and with the same bits.

SB3 maps the actor's tanh output ``a`` to the action space with ``BasePolicy.unscale_action``,
``low + 0.5 * (a + 1) * (high - low)``, and back with ``scale_action``, ``2 * ((x - low) / (high - low)) - 1``.
The drones' action space is ``Box(-1, 1)`` (every bound -1 or 1), where both reduce to one rounding pair:

* ``unscale_action(a)`` is ``-1 + 0.5 * t * 2`` with ``t = fl(a + 1)``. For every float ``a``, ``t`` is 0 or at least
  one ulp of -1 in magnitude (2**-24 in float32, 2**-53 in float64; the floats next to -1 are that far apart), never
  subnormal, so multiplying it by 0.5 and then by 2 is exact, and the result is ``fl(t - 1)``.
* ``scale_action(x)`` is ``2 * (t / 2) - 1`` with ``t = fl(x - (-1)) = fl(x + 1)``; dividing that ``t`` by 2 and
  doubling it is exact, and the result is again ``fl(t - 1)``.

So on the unit box both are :func:`unit_rescale`, ``(x + 1) - 1``, bit for bit (``tests/test_action_scaling.py``
checks every float32 near -1, -0.5, 0, 0.5 and 1, a million random values in [-1, 1] and values far outside it);
for ``x`` in [-1, 1] the result stays in [-1, 1], so ``predict``'s final clip to the bounds changes nothing (a NaN
stays a NaN either way). The league's frozen opponents and
:class:`~policies.central_critic.CentralCriticTD3Policy`'s ``scale_action`` / ``unscale_action`` use it where
:func:`is_unit_box` holds; any other Box keeps SB3's expressions.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces


def is_unit_box(space: object) -> bool:
    """True for a float32 or float64 :class:`gymnasium.spaces.Box` whose every bound is -1 below and 1 above."""
    return (isinstance(space, spaces.Box) and space.dtype in (np.float32, np.float64)
            and bool(np.all(space.low == -1.0)) and bool(np.all(space.high == 1.0)))


def unit_rescale(x: np.ndarray) -> np.ndarray:
    """``BasePolicy.unscale_action(x)`` and ``scale_action(x)`` on the unit box (module docstring): ``(x + 1) - 1``
    in ``x``'s own float dtype."""
    return (x + 1.0) - 1.0
