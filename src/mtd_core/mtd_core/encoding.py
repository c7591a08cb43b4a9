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

from . import encoding_kernels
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
        ends = np.cumsum([0] + [low.size for low, _ in self.bounds.values()])
        self._layout = [(k, ends[i], ends[i + 1], low.shape) for i, (k, (low, _)) in enumerate(self.bounds.items())]
        self._starts = {k: int(a) for k, a, _, _ in self._layout}
        #: A row of the flat encoding as a record: one float64 field of its shape per key, in `keys` order.
        self._record = np.dtype([(k, np.float64, shape) for k, _, _, shape in self._layout])
        #: The kernel's peers when no message arrived: none sent.
        self._nobody = (np.zeros((info.n_sensors, 2)), np.zeros(info.n_sensors, dtype=bool))
        #: Where the kernel writes each part of a row (encoding_kernels.POSITION ...).
        self._at = np.array([self._starts[k] for k in ('position', 'n_targets', 'targets', 'target_mask', 'peers',
                                                       'peer_mask')] + [self.target_slots], dtype=np.int64)

    @staticmethod
    def flat_size(n_sensors, target_slots, share='position'):
        """The length of the flat encoding of a scenario with `n_sensors` (its `size`)."""
        return 3 + 5 * target_slots + 3 * (n_sensors - 1) + (5 * target_slots if share == 'targets' else 0)

    def encode(self, obs, flat=False):
        """{key: float64 array} of one Observation, in `keys` order; with `flat`, the one vector of `flatten`."""
        vectors = np.zeros((1, self.size))
        positions = np.array(obs.position, dtype=float).reshape(1, 2)
        rows = np.array(obs.targets, dtype=float).reshape(-1, 5)        # a writeable C array: the kernel's one type
        self._fill(vectors, obs.sensor_id, positions, rows, np.ones((1, len(rows)), dtype=bool), obs.peers)
        if self.share == 'targets':
            self._peer_targets(vectors, 0, positions[0], obs.peers)
        return self._rows(vectors, flat)[0]

    def encode_step(self, snap, inbox, flat=False):
        """`encode` of every sensor's Observation of the Snapshot `snap`, whose peers are `inbox` less its own message.

        What `engine.observation(snap, i, inbox)` gives, encoded without
        making it: the environment's fast path, all sensors filled from the
        snapshot's arrays in one kernel call.
        """
        n = len(snap.sensors)
        vectors = np.zeros((n, self.size))
        self._fill(vectors, 0, snap.sensors, snap.targets, snap.seen, inbox)
        if self.share == 'targets':
            for i in range(n):
                self._peer_targets(vectors, i, snap.sensors[i], [m for m in inbox if m.sensor_id != i])
        return self._rows(vectors, flat)

    def _fill(self, vectors, first, positions, rows, select, messages):
        """The rows of `vectors` for sensors `first`, `first + 1` ... at `positions`, seeing `rows` where `select`;
        the peers' positions are the last of `messages` from each sensor."""
        sent_positions, sent = self._nobody
        if messages:
            sent_positions, sent = np.zeros((self.info.n_sensors, 2)), np.zeros(self.info.n_sensors, dtype=bool)
            for msg in messages:
                sent_positions[msg.sensor_id] = msg.position
                sent[msg.sensor_id] = True
        encoding_kernels.encode(vectors, self._at, int(first), positions, rows, select, sent_positions, sent)

    def _peer_targets(self, vectors, r, position, messages):
        """Row r's slots of the targets its peers' `messages` saw: each target once (its first row), nearest first."""
        seen = [np.asarray(m.targets, dtype=float).reshape(-1, 5) for m in messages]
        seen = np.concatenate(seen) if seen else np.zeros((0, 5))
        _, first = np.unique(seen[:, 0], return_index=True)
        encoding_kernels.peer_target_slots(vectors, r, self._starts['peer_targets'], self._starts['peer_target_mask'],
                                           self.target_slots, position[0], position[1], seen[np.sort(first)])

    def _rows(self, vectors, flat):
        """The rows of `vectors` as the env hands them out: the vectors, or {key: view of the row} in `keys` order.

        The mappings' arrays are the fields of the rows seen as records of
        `_record`: `tolist` makes all their views in one call, and a dict
        display with the keys written out (those of `bounds`, in order)
        builds each mapping at twice the speed of `dict(zip(keys, ...))`.
        """
        if flat:
            return list(vectors)
        records = vectors.view(self._record)[:, 0].tolist()
        if self.share == 'targets':
            return [{'n_targets': n, 'peer_mask': pm, 'peer_target_mask': ptm, 'peer_targets': pt, 'peers': p,
                     'position': x, 'target_mask': tm, 'targets': t} for n, pm, ptm, pt, p, x, tm, t in records]
        return [{'n_targets': n, 'peer_mask': pm, 'peers': p, 'position': x, 'target_mask': tm, 'targets': t}
                for n, pm, p, x, tm, t in records]

    def message(self, obs):
        """What a sensor sends its peers after deciding: its position, and with `share='targets'` what it sees."""
        targets = obs.targets if self.share == 'targets' else np.zeros((0, 5))
        return PeerMessage(sensor_id=obs.sensor_id, step=obs.step, position=tuple(obs.position), targets=targets)

    def messages_of(self, snap):
        """`message` of every sensor's Observation of the Snapshot `snap`, without making the Observations."""
        return [PeerMessage(sensor_id=i, step=snap.step, position=tuple(position),
                            targets=snap.visible_targets(i) if self.share == 'targets' else np.zeros((0, 5)))
                for i, position in enumerate(snap.sensors)]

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

