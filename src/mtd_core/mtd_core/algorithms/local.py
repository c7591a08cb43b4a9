"""Parker's `Local` baseline: unweighted local force vectors (Autonomous Robots 2002).

Parker compares A-CMOMMT with Random, Fixed and Local; Local is the same
sensor-target and sensor-sensor force profiles summed without any weighting
(paper, section III.B: the weights are what is hand-tuned). Here that means
every weight is 1, `w_shared` too, so no target loses pull for lying in a
peer's FOV and `Parker.target_weights` skips that test: the cheap variant.
Obstacles push as in `Parker` (Fig. 2), since without it a sensor would
press against them.
"""

from .parker import Parker


class Local(Parker):
    name = 'local'
    cooperation = 'implicit'
    defaults = {k: v for k, v in Parker.defaults.items() if not k.startswith('w_')}
    weighted = False
