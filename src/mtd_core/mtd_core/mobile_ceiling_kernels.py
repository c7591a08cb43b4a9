"""Compiled kernels of the mobile ceiling's rollouts (mobile_ceiling.py): loops over ways and steps, not numpy calls.

Each does the IEEE operations of the numpy code it replaced, in the same
order (tests/test_mobile_ceiling.py checks them bit for bit). A way's move
is `geometry_kernels.move_sensor` with the rollout's own rounding of the
slide (`fused` off: products added to 0.0 in turn, as numpy's sum over the
rows of an (N, 2) array does).
"""

from .geometry_kernels import move_sensor
from .jit import njit


@njit
def step_ways(ways, anchors, tau, aim, start, area, vmax, segments):
    """`MobileCeiling.step_ways` in place: from step start[r] on, way r moves towards aim[r] while the step is
    before its interception step tau[r], then towards its anchor's next point anchors[r, u + 1]."""
    horizon = ways.shape[1] - 1
    for r in range(ways.shape[0]):
        for u in range(start[r], horizon):
            x, y = ways[r, u, 0], ways[r, u, 1]
            if u + 1 < tau[r]:
                gx, gy = aim[r, 0], aim[r, 1]
            else:
                gx, gy = anchors[r, u + 1, 0], anchors[r, u + 1, 1]
            ways[r, u + 1, 0], ways[r, u + 1, 1] = move_sensor(x, y, gx - x, gy - y, area, vmax, segments, False)
