"""One sensor's `Observation` as fixed-size arrays, for learned policies (docs/learning.md).

The learning environment (`env`) hands these arrays to a learner and the
`policy` algorithm computes the same ones from the same Observation in
`mtd sim` and in every agent process, so a policy sees in deployment what
it saw in training. Plain numpy, no Gymnasium: the agents need only this.

An encoding holds only what the Observation holds: the sensor's position,
the targets it sees (the `target_slots` nearest, nearest first, with a
mask), how many it sees, and its peers' messages of the step before (each
peer's position by sensor id, with a mask; with `share='targets'` also
the targets the peers saw, nearest first, with a mask).
"""

import numpy as np

from .packets import PeerMessage

#: What a sensor's message carries in the environment and for the `policy` algorithm.
SHARES = ('position', 'targets')
#: The inputs a policy may take: the flat encoding or the hand-picked features of it.
INPUTS = ('flat', 'features')


class Encoding:
    """The arrays of one sensor's Observation: `keys`, `bounds`, `encode`, `flatten` and `features`.

    `info` is the scenario's `WorldInfo`; `target_slots` the targets kept
    of the many a sensor may see; `share` what the peers' messages carry.
    """

    def __init__(self, info, target_slots=8, share='position'):
        if share not in SHARES:
            raise ValueError(f'share must be one of {", ".join(SHARES)}, got {share!r}')
        if isinstance(target_slots, bool) or not isinstance(target_slots, (int, np.integer)) or target_slots < 1:
            raise ValueError(f'target_slots must be a whole number of at least 1, got {target_slots!r}')
        self.info, self.target_slots, self.share = info, int(target_slots), share
        a, t, peers, inf = info.area, self.target_slots, info.n_sensors - 1, np.inf
        targets = (np.tile([0.0, 0.0, -inf, -inf], (t, 1)), np.tile([a, a, inf, inf], (t, 1)))
        bounds = {'position': (np.zeros(2), np.full(2, a)),
                  'targets': targets, 'target_mask': (np.zeros(t), np.ones(t)),
                  'n_targets': (np.zeros(1), np.full(1, inf)),
                  'peers': (np.zeros((peers, 2)), np.full((peers, 2), a)),
                  'peer_mask': (np.zeros(peers), np.ones(peers))}
        if share == 'targets':
            bounds.update(peer_targets=targets, peer_target_mask=(np.zeros(t), np.ones(t)))
        #: {key: (low, high)}, in sorted key order: the order of `flatten` and of Gymnasium's Dict.
        self.bounds = dict(sorted(bounds.items()))
        self.keys = tuple(self.bounds)
        self.size = sum(low.size for low, _ in self.bounds.values())
        #: others[i]: the sensor ids of sensor i's peer slots, in slot order.
        self.others = np.array([[j for j in range(peers + 1) if j != i] for i in range(peers + 1)],
                               dtype=int).reshape(peers + 1, peers)
        ends = np.cumsum([0] + [low.size for low, _ in self.bounds.values()])
        self._layout = [(k, ends[i], ends[i + 1], low.shape) for i, (k, (low, _)) in enumerate(self.bounds.items())]

    @staticmethod
    def flat_size(n_sensors, target_slots, share='position'):
        """The length of the flat encoding of a scenario with `n_sensors` (its `size`)."""
        return 3 + 5 * target_slots + 3 * (n_sensors - 1) + (5 * target_slots if share == 'targets' else 0)

    def encode(self, obs, flat=False):
        """{key: float64 array} of one Observation, in `keys` order; with `flat`, the one vector of `flatten`."""
        return self.encode_many([obs], flat)[0]

    def encode_many(self, observations, flat=False):
        """`encode` of each of `observations`: the rows of one (n, size) array, filled together."""
        vectors, part = self._parts(observations)
        for i, o in enumerate(observations):
            for msg in o.peers:
                slot = msg.sensor_id - (msg.sensor_id > o.sensor_id)
                part['peers'][i, slot] = msg.position
                part['peer_mask'][i, slot] = 1.0
        return self._finish(observations, vectors, part, flat)

    def encode_step(self, observations, inbox, flat=False):
        """`encode_many` of every sensor's Observation of one step, whose peers are `inbox` less its own message.

        What `engine.observation` gives: the environment's fast path, the
        peers of all sensors filled from the one inbox at once.
        """
        vectors, part = self._parts(observations)
        if inbox:
            positions, sent = np.zeros((len(self.others), 2)), np.zeros(len(self.others))
            for msg in inbox:
                positions[msg.sensor_id] = msg.position
                sent[msg.sensor_id] = 1.0
            part['peers'][:] = positions[self.others]
            part['peer_mask'][:] = sent[self.others]
        return self._finish(observations, vectors, part, flat)

    def _parts(self, observations):
        """A zero (n, size) array and {key: its (n, ...) view}, with the positions and target counts filled."""
        n = len(observations)
        vectors = np.zeros((n, self.size))
        part = {k: vectors[:, a:b].reshape((n,) + shape) for k, a, b, shape in self._layout}
        part['position'][:] = [o.position for o in observations]
        part['n_targets'][:, 0] = [len(o.targets) for o in observations]
        return vectors, part

    def _finish(self, observations, vectors, part, flat):
        """Fill the target slots (and the peers' targets), and hand back the rows or their mappings."""
        positions = part['position']
        for i, o in enumerate(observations):
            self._slots(o.targets, positions[i], part['targets'][i], part['target_mask'][i])
            if self.share == 'targets':
                seen = [np.asarray(m.targets, dtype=float).reshape(-1, 5) for m in o.peers]
                seen = np.concatenate(seen) if seen else np.zeros((0, 5))
                _, first = np.unique(seen[:, 0], return_index=True)
                self._slots(seen[np.sort(first)], positions[i], part['peer_targets'][i], part['peer_target_mask'][i])
        if flat:
            return list(vectors)
        return [{k: part[k][i] for k in self.keys} for i in range(len(observations))]

    def message(self, obs):
        """What a sensor sends its peers after deciding: its position, and with `share='targets'` what it sees."""
        targets = obs.targets if self.share == 'targets' else np.zeros((0, 5))
        return PeerMessage(sensor_id=obs.sensor_id, step=obs.step, position=tuple(obs.position), targets=targets)

    def _slots(self, rows, position, slots, mask):
        """Fill `slots` with x, y, vx, vy of the rows nearest `position`, nearest first, and `mask` with 1s."""
        n = len(rows)
        if n == 1:
            slots[0], mask[0] = rows[0, 1:5], 1.0
        elif n:
            d = np.hypot(rows[:, 1] - position[0], rows[:, 2] - position[1])
            keep = np.argsort(d, kind='stable')[:self.target_slots]
            slots[:len(keep)] = rows[keep, 1:5]
            mask[:len(keep)] = 1.0

    def flatten(self, encoded):
        """One float64 vector of `size`: the arrays in `keys` order, each row-major (gymnasium.spaces.flatten)."""
        return np.concatenate([np.asarray(encoded[k], dtype=float).ravel() for k in self.keys])

    def unflatten(self, vector):
        out, at = {}, 0
        for key, (low, _) in self.bounds.items():
            out[key] = np.asarray(vector[at:at + low.size], dtype=float).reshape(low.shape)
            at += low.size
        return out

    def features(self, encoded):
        """FEATURES of an encoding: a few numbers of order one that a small policy can weigh.

        Offsets are in FOV reaches from the sensor, velocities in target
        speeds. A target is taken to be a peer's too when it lies in the FOV
        drawn around that peer's last position (obstacles aside): the targets
        only this sensor holds are what the k = 1 fraction counts.
        """
        info = self.info
        reach, position = info.fov.reach, encoded['position']
        f = np.zeros(len(FEATURES))
        targets = encoded['targets'][encoded['target_mask'] > 0]
        peers = encoded['peers'][encoded['peer_mask'] > 0]
        if len(targets):
            offsets = (targets[:, 0:2] - position) / reach
            mine = ~info.fov.contains(targets[None, :, 0:2] - peers[:, None, :]).any(axis=0) if len(peers) else \
                np.ones(len(targets), dtype=bool)
            n_mine = int(mine.sum())
            f[0:2] = len(targets) / self.target_slots, n_mine / self.target_slots
            f[2:4] = offsets.mean(axis=0)
            if n_mine:
                f[4:6] = offsets[mine].mean(axis=0)
            f[6:8] = targets[:, 2:4].mean(axis=0) / info.target_speed
        if len(peers):
            away = position - peers
            distance = np.maximum(np.hypot(away[:, 0], away[:, 1]), 1e-9)
            pull = np.exp(-distance / (2.0 * reach))
            f[8:10] = (away * (pull / distance)[:, None]).sum(axis=0)
            f[10] = pull.max()
        half = info.area / 2.0
        f[11:13] = (position - half) / half
        return f


#: The names of `Encoding.features`, in order.
FEATURES = ('seen', 'only_mine', 'target_dx', 'target_dy', 'only_mine_dx', 'only_mine_dy', 'target_vx', 'target_vy',
            'peer_push_x', 'peer_push_y', 'nearest_peer', 'centre_dx', 'centre_dy')

