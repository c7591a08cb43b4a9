"""A learned policy as an algorithm: what `mtd_core.env` trained, run by `mtd sim`, `experiments` and `launch`.

A policy maps a sensor's encoded observation (`encoding.Encoding`, the
arrays the environment gave it in training) to its displacement. This one
is a small neural network read from a `.npz` file named by the parameter
`weights` (a scenario's `algorithms: {policy: {weights: FILE}}`, a relative
path taken from the directory mtd runs in). The file holds:

- `input`: `features` (the encoding's hand-picked FEATURES) or `flat`
  (the whole flat encoding), `target_slots` and `share` (the Encoding's);
- `layers`: L, then `w0, b0, ..., w{L-1}, b{L-1}`: `x -> tanh(x w + b)`
  layer by layer; the last layer's two outputs times `sensor_speed` are
  the displacement. L = 1 is a linear policy squashed by tanh.

After deciding, the sensor sends what the environment's sensors sent in
training (`Encoding.message`), so the peers' part of the encoding is the
same in deployment. The network is deterministic: `rng` is not drawn from.
"""

import zipfile

import numpy as np

from ..encoding import FEATURES, INPUTS, SHARES, Encoding
from .base import Algorithm
from .plugins import AlgorithmError

#: Bytes of a weights file read at most: a small network is a few KiB.
MAX_WEIGHTS_BYTES = 64 << 20


def save_weights(path, layers, input='features', target_slots=8, share='position'):
    """Write `layers` ([(w, b), ...]) and the encoding they take as a weights file."""
    arrays = {f'{name}{i}': np.asarray(a, dtype=float) for i, (w, b) in enumerate(layers)
              for name, a in (('w', w), ('b', b))}
    np.savez(path, input=np.array(input), target_slots=np.array(int(target_slots)), share=np.array(share),
             layers=np.array(len(layers)), **arrays)


class Network:
    """The layers of a weights file and the encoding they take; `problem(info)` says whether they fit a scenario."""

    def __init__(self, path):
        self.path = path
        try:
            with np.load(path, allow_pickle=False) as data:
                self.input, self.share = str(data['input']), str(data['share'])
                self.target_slots, n = int(data['target_slots']), int(data['layers'])
                self.layers = [(np.array(data[f'w{i}'], dtype=float), np.array(data[f'b{i}'], dtype=float))
                               for i in range(n)]
        except FileNotFoundError:
            raise AlgorithmError(f'{path}: no such weights file') from None
        except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile) as exc:
            raise AlgorithmError(f'{path}: not a policy weights file ({type(exc).__name__}: '
                                 f'{" ".join(str(exc).split())[:120]})') from None
        problem = self._shape_problem()
        if problem:
            raise AlgorithmError(f'{path}: {problem}')

    def _shape_problem(self):
        if self.input not in INPUTS:
            return f'input must be one of {", ".join(INPUTS)}, got {self.input[:40]!r}'
        if self.share not in SHARES:
            return f'share must be one of {", ".join(SHARES)}, got {self.share[:40]!r}'
        if not 1 <= self.target_slots <= 1000:
            return f'target_slots must be in [1, 1000], got {self.target_slots}'
        if not self.layers:
            return 'has no layers'
        for i, (w, b) in enumerate(self.layers):
            if w.ndim != 2 or b.shape != (w.shape[1],):
                return f'layer {i}: w{i} must be (inputs, outputs) and b{i} (outputs,), got {w.shape} and {b.shape}'
            if i and w.shape[0] != self.layers[i - 1][0].shape[1]:
                return f'layer {i} takes {w.shape[0]} inputs, layer {i - 1} gives {self.layers[i - 1][0].shape[1]}'
            if not (np.isfinite(w).all() and np.isfinite(b).all()):
                return f'layer {i} holds a number that is not finite'
        if self.layers[-1][0].shape[1] != 2:
            return f'the last layer must give 2 outputs (dx, dy), gives {self.layers[-1][0].shape[1]}'
        return None

    def problem(self, n_sensors):
        """What keeps these layers from the input they take in a scenario of `n_sensors` sensors, or None."""
        size = len(FEATURES) if self.input == 'features' else Encoding.flat_size(n_sensors, self.target_slots,
                                                                                  self.share)
        if self.layers[0][0].shape[0] != size:
            where = f'{n_sensors} sensors, {self.target_slots} target slots' if self.input == 'flat' else 'features'
            return f'{self.path}: layer 0 takes {self.layers[0][0].shape[0]} inputs, the {self.input} input ' \
                   f'({where}) has {size}'
        return None

    def __call__(self, x):
        for w, b in self.layers:
            x = np.tanh(x @ w + b)
        return x


def weights_problem(weights, n_sensors=None):
    """The one line of what is wrong with the `weights` parameter (for `n_sensors` sensors), or None.

    Read when a scenario is checked, before any run starts.
    """
    if not weights:
        return 'missing: name the weights file of the policy (.npz), e.g. algorithms: {policy: {weights: FILE}}'
    try:
        network = Network(weights)
    except AlgorithmError as exc:
        return str(exc)
    return None if n_sensors is None else network.problem(n_sensors)


class Policy(Algorithm):
    name = 'policy'
    cooperation = 'implicit'
    shares = SHARES
    defaults = {'weights': ''}

    def __init__(self, sensor_id, info, params, rng):
        super().__init__(sensor_id, info, params, rng)
        problem = weights_problem(params['weights'], info.n_sensors)
        if problem:
            raise AlgorithmError(f'algorithms.policy.weights: {problem}')
        self.network = Network(params['weights'])
        self.encoding = Encoding(info, self.network.target_slots, self.network.share)

    def inputs(self, obs):
        if self.network.input == 'features':
            return self.encoding.features(self.encoding.encode(obs))
        return self.encoding.encode(obs, flat=True)

    def decide(self, obs):
        return self.info.sensor_speed * self.network(self.inputs(obs))

    def message(self, obs):
        return self.encoding.message(obs)
