"""The coordination network (thesis sec. 4.2, Table 4.1; sec. 5.2, Table 5.1) as weight arrays.

Weights are given as YAML tables ``{'L3L2': 10.0, ...}`` (sender then receiver, mm as in the thesis) and become
arrays ``W[n, i, j]`` (mechanism n = 0..3, sender i -> receiver j, metres), so that the PEP radius of eq. 4.2 is
``r_pep = r_pep_nom + einsum('ni,nij->j', m, W)``. Mechanism 0 has no weight: its layer holds the neighbour
adjacency (1 = the two legs inhibit each other's swing onset).

Leg loss (Table 5.1): a lost leg is removed (its rows and columns are zeroed) and the extra couplings between
two legs that were both neighbours of the lost leg (the bridges) are activated with the Table 5.1 weights
(mechanisms 1 and 2; no mechanism 3). Mechanism 0 (swing inhibition) joins a bridge only where
``mechanism0_bridges`` lists it for that lost leg (with two legs lost, on every bridge). The thesis does not say
which bridges inhibit; with all of them a lost middle leg makes the contralateral middle leg a neighbour of four
legs that can only swing alone, which caps the duty factor at 2/3 and forward speed at 50 mm/s (the same as a
lost front or hind leg, not a third below the intact 90 mm/s, sec. 5.2). Inhibition on the ipsilateral bridge
only (L1-L3) leaves the five-leg ring L1-R1-R2-R3-L3, in which two legs swing at once: 62 mm/s (gait sweep).
"""
from typing import Iterable, Mapping, Sequence, Tuple

import numpy as np

from crawler_msgs_py.layout import LEGS, NEIGHBOURS

IDX = {leg: i for i, leg in enumerate(LEGS)}

# Table 4.1 (mm, sender->receiver)
DEFAULT_K1_MM = {'L3L2': 10.0, 'L2L1': 10.0, 'R3R2': 10.0, 'R2R1': 10.0}
DEFAULT_K2_MM = {'L3L2': 5.0, 'L2L1': 5.0, 'L3R3': 5.0, 'L2R2': 5.0, 'L1R1': 10.0,
                 'R3R2': 5.0, 'R2R1': 5.0, 'R3L3': 5.0, 'R2L2': 5.0, 'R1L1': 10.0}
DEFAULT_K3_MM = {'L2L3': 5.0, 'L1L2': 5.0, 'L3R3': 5.0, 'L2R2': 5.0, 'L1R1': 5.0,
                 'R2R3': 5.0, 'R1R2': 5.0, 'R3L3': 5.0, 'R2L2': 5.0, 'R1L1': 5.0}
# Fig. 4.8: the four k2 weights that turn the waves of protractions rearward.
REARWARD_K2_MM = {'R1L1': 5.0, 'L1R1': 5.0, 'R3L3': 10.0, 'L3R3': 10.0}
# Table 5.1: couplings activated on leg loss (mm).
LOSS_K1_MM = {'L3L1': 5.0, 'R3R1': 5.0}
LOSS_K2_MM = {'L3L1': 5.0, 'R3R1': 5.0, 'L2R1': 10.0, 'R1L2': 5.0, 'L1R2': 5.0, 'R2L1': 10.0,
              'L3R2': 10.0, 'R2L3': 10.0, 'L2R3': 10.0, 'R3L2': 10.0}
# Bridges that also get mechanism 0, per single lost leg (see the module docstring): a lost front or hind leg has
# one bridge; a lost middle leg only the ipsilateral one.
MECHANISM0_BRIDGES = {'L1': ['L2R1'], 'L2': ['L1L3'], 'L3': ['L2R3'],
                      'R1': ['R2L1'], 'R2': ['R1R3'], 'R3': ['R2L3']}


def parse_pair(key: str) -> Tuple[int, int]:
    """'L3L2' -> (sender index, receiver index)."""
    key = str(key).strip().upper()
    if len(key) != 4 or key[:2] not in IDX or key[2:] not in IDX or key[:2] == key[2:]:
        raise ValueError(f'weight key {key!r}: expected <sender><receiver>, two different legs of {LEGS}')
    return IDX[key[:2]], IDX[key[2:]]


def table_to_matrix(table: Mapping[str, float], scale: float = 1e-3) -> np.ndarray:
    """{'L3L2': 10} (mm) -> (6, 6) sender x receiver matrix in metres."""
    W = np.zeros((6, 6))
    for key, v in (table or {}).items():
        i, j = parse_pair(key)
        v = float(v)
        if not np.isfinite(v):
            raise ValueError(f'weight {key}: not finite')
        W[i, j] = v * scale
    return W


def adjacency(pairs: Iterable[Tuple[str, str]] = None) -> np.ndarray:
    """(6, 6) bool, symmetric: the mechanism-0 neighbourhood."""
    A = np.zeros((6, 6), bool)
    if pairs is None:
        pairs = [(a, b) for a, ns in NEIGHBOURS.items() for b in ns]
    for a, b in pairs:
        A[IDX[a], IDX[b]] = A[IDX[b], IDX[a]] = True
    return A


def bridge_pairs(lost: Iterable[str]) -> set:
    """Unordered pairs {a, b} of functional legs that were both neighbours of a lost leg (Fig. 5.1/5.2)."""
    lost = set(lost)
    out = set()
    for l in lost:
        ns = [n for n in NEIGHBOURS[l] if n not in lost]
        for a in ns:
            for b in ns:
                if a < b:
                    out.add((a, b))
    return out


def check_mechanism0_bridges(table: Mapping[str, Sequence[str]]) -> dict:
    """{lost leg: [pair keys]} checked: every key a leg, every pair two neighbours of it -> {leg: {(a, b)}}."""
    out = {}
    for leg, pairs in (table or {}).items():
        if leg not in IDX:
            raise ValueError(f'mechanism-0 bridges: {leg!r} is no leg of {LEGS}')
        out[leg] = set()
        for key in pairs or ():
            i, j = parse_pair(key)
            a, b = sorted((LEGS[i], LEGS[j]))
            if a not in NEIGHBOURS[leg] or b not in NEIGHBOURS[leg]:
                raise ValueError(f'mechanism-0 bridge {key} for lost {leg}: both legs must be neighbours of {leg} '
                                 f'({", ".join(NEIGHBOURS[leg])})')
            out[leg].add((a, b))
    return out


def inhibiting_bridges(lost: Sequence[str], mechanism0_bridges: Mapping = None) -> set:
    """The bridge pairs of ``lost`` that get mechanism 0: those listed for a single lost leg, every bridge when
    two legs are lost (four legs need every inhibition), every bridge when no table is given (Table 5.1)."""
    bridges = bridge_pairs(lost)
    if mechanism0_bridges is None or len(tuple(lost)) != 1:
        return bridges
    return bridges & check_mechanism0_bridges(mechanism0_bridges).get(tuple(lost)[0], set())


def build_weights(k1: Mapping, k2: Mapping, k3: Mapping, lost: Sequence[str] = (),
                  loss_k1: Mapping = None, loss_k2: Mapping = None,
                  mechanisms_enabled: Sequence[bool] = (True, True, True, True),
                  scale: float = 1e-3, mechanism0_bridges: Mapping = None) -> Tuple[np.ndarray, np.ndarray]:
    """Return (W (4, 6, 6) float, A (6, 6) bool) for the given set of lost legs.

    W[0] is the mechanism-0 adjacency as 0/1 (kept in the stack so all four layers index alike), W[1..3]
    the weights in metres. A lost leg neither sends nor receives; the bridging couplings of Table 5.1 become
    active in the same call, so the caller can switch networks within one control step. ``mechanism0_bridges``
    ({lost leg: ['L1L3', ...]}): the bridges with swing inhibition (``inhibiting_bridges``).
    """
    lost = tuple(lost)
    for l in lost:
        if l not in IDX:
            raise ValueError(f'unknown leg {l!r}, expected one of {LEGS}')
    W = np.zeros((4, 6, 6))
    W[1] = table_to_matrix(k1, scale)
    W[2] = table_to_matrix(k2, scale)
    W[3] = table_to_matrix(k3, scale)
    A = adjacency()
    if lost:
        bridges = bridge_pairs(lost)
        inhibiting = inhibiting_bridges(lost, mechanism0_bridges)
        L1m = table_to_matrix(loss_k1 or {}, scale)
        L2m = table_to_matrix(loss_k2 or {}, scale)
        for a, b in bridges:
            i, j = IDX[a], IDX[b]
            if (a, b) in inhibiting:
                A[i, j] = A[j, i] = True
            for (s, r) in ((i, j), (j, i)):
                # Table 5.1 entries are new couplings; the pairs are no neighbours in the intact network.
                if L1m[s, r] != 0:
                    W[1, s, r] = L1m[s, r]
                if L2m[s, r] != 0:
                    W[2, s, r] = L2m[s, r]
        for l in lost:
            k = IDX[l]
            W[:, k, :] = 0.0
            W[:, :, k] = 0.0
            A[k, :] = A[:, k] = False
    if not mechanisms_enabled[0]:
        A[:] = False
    W[0] = A.astype(float)
    for n, on in enumerate(mechanisms_enabled):
        if not on and n > 0:
            W[n] = 0.0
    return W, A
