"""The field's multi-target tracking metrics: GOSPA, OSPA, SIAP, identity switches.

Every function here compares, at one planning step, the positions of the true
OIs present, ``X = {x_1 .. x_m}`` (m, 2), with the position means of the
confirmed tracks, ``Y = {y_1 .. y_k}`` (k, 2), in metres;
:class:`TrackingScore` accumulates them over an episode into the metrics of
``metrics.json`` (:mod:`jet_mj.metrics`) and the per-step series of
``trajectory.npz``. ``d(x, y)`` is the Euclidean distance in the plane, m, and
``d_c(x, y) = min(d(x, y), c)`` the distance cut off at ``c``. Every optimal
assignment is SciPy's ``linear_sum_assignment`` on a rectangular cost matrix,
OIs as rows and tracks as columns.

GOSPA (Rahmathullah, Garcia-Fernandez, Svensson, "Generalized optimal
sub-pattern assignment metric", FUSION 2017), for ``m <= k`` (swap the roles
otherwise)::

    d_p^(c,alpha)(X, Y) = ( min_pi  sum_{i=1..m} d_c(x_i, y_pi(i))^p
                            + c^p / alpha * (k - m) )^(1/p)          [m]

with ``pi`` over the injections of the smaller set into the larger one. The
distance splits into three parts, each in m^p, that sum to ``d^p``:

* localisation: ``sum d(x_i, y_pi(i))^p`` over the assigned pairs closer than ``c``;
* missed: ``c^p / alpha`` per OI left unassigned, and ``c^p / 2`` per assigned
  pair at ``d >= c``;
* false: ``c^p / alpha`` per track left unassigned, and ``c^p / 2`` per assigned
  pair at ``d >= c``.

For ``alpha = 2`` (the default, the only value for which GOSPA counts a pair
at ``d >= c`` as one missed OI and one false track) these are the paper's
localisation, missed and false terms, and Stone Soup's ``GOSPAMetric``
(``switching_penalty = 0``) gives the same four numbers.

OSPA (Schuhmacher, Vo, Vo, "A consistent metric for performance evaluation of
multi-object filters", IEEE TSP 2008), for ``m <= k``, ``n = max(m, k)``::

    d_p^(c)(X, Y) = ( (1/n) (min_pi sum_{i=1..m} d_c(x_i, y_pi(i))^p
                             + c^p (k - m)) )^(1/p)                   [m]

and 0 when both sets are empty. The minimum is over ``d_c^p`` as the paper
defines it. (Stone Soup's ``OSPAMetric`` minimises ``sum d_c`` and then sums
``d_c^p`` over that assignment: the same number for ``p = 1``, the default
here, and for ``p > 1`` whenever both assignments coincide.)

The association of tracks to OIs (SIAP, identity switches, fragmentations),
with ``D`` = ``siap_association_m``, at each step:

1. *Kept pairs*: an OI and its primary track of the step before stay paired
   while both are there and closer than ``D`` (as CLEAR MOT keeps its
   correspondences, Bernardin and Stiefelhagen 2008): a second track coming
   near an OI does not take it over by being a little closer.
2. *Primary pairs*: the kept pairs, and among the other OIs and tracks the
   one-to-one assignment that minimises ``sum d_D(x_i, y_pi(i))^2`` (the GOSPA
   assignment with cut-off ``D`` and ``p = 2``), keeping its pairs with
   ``d < D``. An OI has at most one primary track: its *associated track* at
   that step.
3. *Duplicates*: every other track closer than ``D`` to a present OI is
   associated with the nearest such OI (the lowest index on a tie). An OI
   with a duplicate always has a primary track (else the assignment would
   pair them), so duplicates raise the ambiguity and never the completeness.
4. Every remaining track is *spurious* at that step.

SIAP (Votruba et al., "Single Integrated Air Picture (SIAP) metrics
implementation", 2001), as Stone Soup's ``SIAPMetrics`` computes it, summed
over the steps ``t`` of the episode: ``J(t)`` OIs present, ``JT(t)`` of them
associated, ``N(t)`` tracks, ``NA(t)`` of them associated (primary or
duplicate), ``PA(t)`` the sum of the associated tracks' distances to their
OIs, m::

    completeness          C  = sum JT / sum J              (null when sum J = 0)
    ambiguity             A  = sum NA / sum JT             (null when sum JT = 0)
    spuriousness          S  = sum (N - NA) / sum N        (null when sum N = 0)
    positional accuracy   PA = sum PA / sum NA   [m]       (null when sum NA = 0)

Stone Soup reports 0, 1, 0 and 0 where these are null.

Per OI, over the steps at which the OI is present (in order):

* an *identity switch* is a step at which the OI's associated track id differs
  from its associated track id at the last preceding step at which it had one;
* a *fragmentation* is a step at which the OI has an associated track, had none
  at the step before, and had one at some preceding step (an associated ->
  unassociated -> associated interruption). A track re-found under a new id
  after a gap is one fragmentation and one identity switch.

Everything is plain NumPy and SciPy, deterministic: the same inputs give the
same numbers bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from jet_mj.scenario_limits import check_number, check_positive

NO_TRACK = -1
"""The id of "no associated track", and the OI index of a spurious track."""


@dataclass(frozen=True, kw_only=True)
class MetricsConfig:
    """The ``[metrics]`` section: parameters of the tracking metrics (module notes).

    Attributes
    ----------
    gospa_c_m : GOSPA cut-off distance ``c``, metres, in (0, 50]; default 2 m.
    gospa_p : GOSPA order ``p``, in [1, 10]; default 2.
    gospa_alpha : GOSPA cardinality weight ``alpha``, in (0, 2]; default 2 (the form
        whose distance splits into localisation, missed and false parts).
    ospa_c_m : OSPA cut-off distance ``c``, metres, in (0, 50]; default 2 m.
    ospa_p : OSPA order ``p``, in [1, 10]; default 1.
    siap_association_m : distance ``D`` under which a track is associated with an OI
        (SIAP, identity switches, fragmentations), metres, in (0, 50]; default 1 m, the
        distance within which a confirmed track counts as tracking an OI elsewhere in
        the metrics (``discovery_time_s``, ``tracked_at_end``).
    """

    gospa_c_m: float = 2.0
    gospa_p: float = 2.0
    gospa_alpha: float = 2.0
    ospa_c_m: float = 2.0
    ospa_p: float = 1.0
    siap_association_m: float = 1.0

    def __post_init__(self) -> None:
        check_positive("metrics.gospa_c_m", self.gospa_c_m)
        check_number("metrics.gospa_p", self.gospa_p)
        check_positive("metrics.gospa_alpha", self.gospa_alpha)
        check_positive("metrics.ospa_c_m", self.ospa_c_m)
        check_number("metrics.ospa_p", self.ospa_p)
        check_positive("metrics.siap_association_m", self.siap_association_m)


def distances(truth_xy: np.ndarray, track_xy: np.ndarray) -> np.ndarray:
    """``d(x_i, y_j)``, (m, k), m: OIs as rows, tracks as columns."""
    truth = np.asarray(truth_xy, dtype=float).reshape(-1, 2)
    tracks = np.asarray(track_xy, dtype=float).reshape(-1, 2)
    diff = truth[:, None, :] - tracks[None, :, :]
    return np.sqrt(np.sum(diff * diff, axis=-1))


def _assign(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the minimum-cost assignment of a rectangular matrix."""
    if cost.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    from scipy.optimize import linear_sum_assignment  # not at import: the CLI starts lean

    rows, cols = linear_sum_assignment(cost)
    return rows.astype(np.int64), cols.astype(np.int64)


@dataclass(frozen=True, kw_only=True)
class Gospa:
    """GOSPA at one step (module notes).

    Attributes
    ----------
    distance_m : ``d_p^(c,alpha)``, m.
    localisation, missed, false : its parts, m^p; they sum to ``distance_m ** p``.
    """

    distance_m: float
    localisation: float
    missed: float
    false: float


def gospa(truth_xy: np.ndarray, track_xy: np.ndarray, *, c_m: float, p: float,
          alpha: float = 2.0) -> Gospa:
    """GOSPA between true OI positions (m, 2) and track positions (k, 2), m.

    Parameters
    ----------
    truth_xy, track_xy : positions, m.
    c_m : cut-off ``c``, m.
    p : order, at least 1.
    alpha : cardinality weight in (0, 2].

    Returns
    -------
    The distance, m, and its localisation, missed and false parts, m^p.

    Examples
    --------
    >>> gospa([[0.0, 0.0]], [], c_m=2.0, p=2).distance_m  # one missed OI: (c^p / 2)^(1/p)
    1.4142135623730951
    """
    d = distances(truth_xy, track_xy)
    m, k = d.shape
    dummy = c_m**p / alpha
    loc = missed = false = 0.0
    rows, cols = _assign(np.where(d < c_m, d, c_m) ** p)
    for i, j in zip(rows, cols, strict=True):
        if d[i, j] < c_m:
            loc += float(d[i, j]) ** p
        else:  # a pair beyond the cut-off: one missed OI and one false track
            missed += c_m**p / 2.0
            false += c_m**p / 2.0
    missed += (m - len(rows)) * dummy
    false += (k - len(cols)) * dummy
    return Gospa(distance_m=(loc + missed + false) ** (1.0 / p), localisation=loc,
                 missed=missed, false=false)


def ospa(truth_xy: np.ndarray, track_xy: np.ndarray, *, c_m: float, p: float) -> float:
    """OSPA between true OI positions (m, 2) and track positions (k, 2), m (module notes).

    Examples
    --------
    >>> ospa([[0.0, 0.0]], [[3.0, 4.0]], c_m=2.0, p=1)  # beyond the cut-off: c
    2.0
    """
    d = distances(truth_xy, track_xy)
    n = max(d.shape)
    if n == 0:
        return 0.0
    capped = np.where(d < c_m, d, c_m) ** p
    rows, cols = _assign(capped)
    total = float(np.sum(capped[rows, cols])) + (n - len(rows)) * c_m**p
    return (total / n) ** (1.0 / p)


@dataclass(frozen=True, kw_only=True)
class Association:
    """The association of one step (module notes).

    Attributes
    ----------
    oi_track : (m,) per OI, the index (into the tracks) of its primary track, or
        :data:`NO_TRACK`.
    track_oi : (k,) per track, the OI it is associated with (primary or duplicate),
        or :data:`NO_TRACK` for a spurious track.
    track_error_m : (k,) per track, its distance to that OI, m (NaN when spurious).
    """

    oi_track: np.ndarray
    track_oi: np.ndarray
    track_error_m: np.ndarray


def associate(truth_xy: np.ndarray, track_xy: np.ndarray, *, distance_m: float,
              keep: Sequence[tuple[int, int]] = ()) -> Association:
    """Associate tracks (k, 2) with true OIs (m, 2) closer than ``distance_m``, m.

    ``keep`` lists the (OI, track) index pairs of the step before (module notes,
    "Kept pairs"); each stays paired if closer than ``distance_m``.
    """
    d = distances(truth_xy, track_xy)
    m, k = d.shape
    oi_track = np.full(m, NO_TRACK, dtype=np.int64)
    track_oi = np.full(k, NO_TRACK, dtype=np.int64)
    for i, j in keep:
        if d[i, j] < distance_m and oi_track[i] == NO_TRACK and track_oi[j] == NO_TRACK:
            oi_track[i], track_oi[j] = j, i
    free_oi = np.flatnonzero(oi_track == NO_TRACK)
    free_track = np.flatnonzero(track_oi == NO_TRACK)
    sub = d[np.ix_(free_oi, free_track)]
    rows, cols = _assign(np.where(sub < distance_m, sub, distance_m) ** 2)
    for i, j in zip(free_oi[rows], free_track[cols], strict=True):
        if d[i, j] < distance_m:
            oi_track[i], track_oi[j] = j, i
    for j in range(k):
        if track_oi[j] == NO_TRACK and m:
            i = int(np.argmin(d[:, j]))
            if d[i, j] < distance_m:
                track_oi[j] = i
    error = np.array([d[i, j] if i != NO_TRACK else np.nan for j, i in enumerate(track_oi)],
                     dtype=float)
    return Association(oi_track=oi_track, track_oi=track_oi, track_error_m=error)


@dataclass(frozen=True, kw_only=True)
class TrackingStep:
    """The tracking metrics of one planning step (the per-step series of ``trajectory.npz``).

    Attributes
    ----------
    gospa_m, gospa_localisation, gospa_missed, gospa_false : GOSPA (m) and its parts (m^p).
    ospa_m : OSPA, m.
    oi_present : (m,) per OI of the episode, whether it was present (scored).
    oi_track : (m,) per OI of the episode, the id of its associated (primary) track, or
        :data:`NO_TRACK` (also for an OI not present).
    track_oi : (k,) per confirmed track, the OI it is associated with, or :data:`NO_TRACK`.
    """

    gospa_m: float
    gospa_localisation: float
    gospa_missed: float
    gospa_false: float
    ospa_m: float
    oi_present: np.ndarray
    oi_track: np.ndarray
    track_oi: np.ndarray


def score_step(truth_xy: np.ndarray, track_ids: np.ndarray | list[int], track_xy: np.ndarray,
               config: MetricsConfig, present: np.ndarray | None = None,
               previous: np.ndarray | None = None) -> tuple[TrackingStep, Association]:
    """GOSPA, OSPA and the association of one step.

    Parameters
    ----------
    truth_xy : (m, 2) positions of every OI of the episode, m.
    track_ids : (k,) ids of the confirmed tracks.
    track_xy : (k, 2) their position means, m.
    config : the metric parameters.
    present : (m,) which OIs are in the arena (None: all); the others are left out.
    previous : (m,) the ``oi_track`` of the step before (None: the first step).

    Returns
    -------
    The step's record (OI indices of the whole episode) and the association over the
    present OIs only.
    """
    truth = np.asarray(truth_xy, dtype=float).reshape(-1, 2)
    mask = np.ones(len(truth), dtype=bool) if present is None else np.asarray(present, bool)
    index = np.flatnonzero(mask)
    here = truth[index]
    tracks = np.asarray(track_xy, dtype=float).reshape(-1, 2)
    ids = np.asarray(track_ids, dtype=np.int64).reshape(-1)
    g = gospa(here, tracks, c_m=config.gospa_c_m, p=config.gospa_p, alpha=config.gospa_alpha)
    o = ospa(here, tracks, c_m=config.ospa_c_m, p=config.ospa_p)
    column = {int(tid): j for j, tid in enumerate(ids)}
    keep = [] if previous is None else [
        (i, column[int(previous[j])]) for i, j in enumerate(index)
        if int(previous[j]) in column]
    assoc = associate(here, tracks, distance_m=config.siap_association_m, keep=keep)
    oi_track = np.full(len(truth), NO_TRACK, dtype=np.int64)
    for i, j in enumerate(assoc.oi_track):
        if j != NO_TRACK:
            oi_track[index[i]] = ids[j]
    track_oi = np.array([index[i] if i != NO_TRACK else NO_TRACK for i in assoc.track_oi],
                        dtype=np.int64)
    step = TrackingStep(gospa_m=g.distance_m, gospa_localisation=g.localisation,
                        gospa_missed=g.missed, gospa_false=g.false, ospa_m=o,
                        oi_present=mask.copy(), oi_track=oi_track, track_oi=track_oi)
    return step, assoc


def identity_switches(oi_track: np.ndarray, present: np.ndarray | None = None) -> list[int]:
    """Identity switches per OI from its associated track ids (K, m) (module notes)."""
    ids = np.asarray(oi_track, dtype=np.int64)
    ids = ids[:, None] if ids.ndim == 1 else ids
    mask = np.ones(ids.shape, dtype=bool) if present is None else np.asarray(present, bool)
    out = []
    for j in range(ids.shape[1]):
        seq = ids[mask[:, j], j]
        seq = seq[seq != NO_TRACK]
        out.append(int(np.count_nonzero(seq[1:] != seq[:-1])))
    return out


def fragmentations(oi_track: np.ndarray, present: np.ndarray | None = None) -> list[int]:
    """Fragmentations per OI from its associated track ids (K, m) (module notes)."""
    ids = np.asarray(oi_track, dtype=np.int64)
    ids = ids[:, None] if ids.ndim == 1 else ids
    mask = np.ones(ids.shape, dtype=bool) if present is None else np.asarray(present, bool)
    out = []
    for j in range(ids.shape[1]):
        held = ids[mask[:, j], j] != NO_TRACK
        starts = held[1:] & ~held[:-1]  # associated again after a step without
        seen = np.cumsum(held)[:-1] > 0  # ... and associated at some preceding step
        out.append(int(np.count_nonzero(starts & seen)))
    return out


def _ratio(num: float, den: float) -> float | None:
    return num / den if den else None


class TrackingScore:
    """Accumulates the tracking metrics over an episode, one :meth:`step` per planning step.

    It keeps five floats per step (the GOSPA series and OSPA) and counts the rest as
    it goes; the identity switches and fragmentations are those of
    :func:`identity_switches` and :func:`fragmentations` over the steps' ``oi_track``.

    Parameters
    ----------
    n_targets : the episode's OIs ``m`` (present or not).
    config : the metric parameters.
    """

    def __init__(self, n_targets: int, config: MetricsConfig | None = None) -> None:
        self.m = n_targets
        self.config = config or MetricsConfig()
        self._series: dict[str, list[float]] = {name: [] for name in _SERIES}
        self._previous: np.ndarray | None = None
        self._j = self._jt = self._n = self._na = 0
        self._pa = 0.0
        # Per OI, over its present steps: its last associated track id, whether it had
        # one at its last present step, and the counts.
        self._last_id = np.full(n_targets, NO_TRACK, dtype=np.int64)
        self._held = np.zeros(n_targets, dtype=bool)
        self._switches = np.zeros(n_targets, dtype=np.int64)
        self._fragments = np.zeros(n_targets, dtype=np.int64)

    def step(self, truth_xy: np.ndarray, track_ids: np.ndarray | list[int],
             track_xy: np.ndarray, present: np.ndarray | None = None) -> TrackingStep:
        """Score one planning step (arguments as for :func:`score_step`)."""
        record, assoc = score_step(truth_xy, track_ids, track_xy, self.config, present,
                                   self._previous)
        self._previous = record.oi_track
        for name in _SERIES:
            self._series[name].append(getattr(record, name))
        associated = assoc.track_oi != NO_TRACK
        self._j += int(np.count_nonzero(record.oi_present))
        self._jt += int(np.count_nonzero(assoc.oi_track != NO_TRACK))
        self._n += len(assoc.track_oi)
        self._na += int(np.count_nonzero(associated))
        self._pa += float(np.sum(assoc.track_error_m[associated]))
        here, ids = record.oi_present, record.oi_track
        held = here & (ids != NO_TRACK)
        seen = self._last_id != NO_TRACK
        self._switches += held & seen & (ids != self._last_id)
        self._fragments += held & seen & ~self._held
        self._held = np.where(here, held, self._held)
        self._last_id = np.where(held, ids, self._last_id)
        return record

    def episode_metrics(self) -> dict[str, Any]:
        """The episode's tracking metrics, by their names in :data:`jet_mj.metrics.METRICS`."""
        out: dict[str, Any] = {}
        for name, metric in zip(_SERIES[:4], ("gospa", "gospa_localisation", "gospa_missed",
                                              "gospa_false"), strict=True):
            values, unit = self._series[name], "_m" if name == "gospa_m" else ""
            out[f"{metric}_mean{unit}"] = float(np.mean(values)) if values else None
            out[f"{metric}_final{unit}"] = float(values[-1]) if values else None
        ospa_values = self._series["ospa_m"]
        out["ospa_mean_m"] = float(np.mean(ospa_values)) if ospa_values else None
        out["siap_completeness"] = _ratio(self._jt, self._j)
        out["siap_ambiguity"] = _ratio(self._na, self._jt)
        out["siap_spuriousness"] = _ratio(self._n - self._na, self._n)
        out["siap_positional_accuracy_m"] = _ratio(self._pa, self._na)
        out["id_switches"] = [int(v) for v in self._switches]
        out["fragmentations"] = [int(v) for v in self._fragments]
        return out


_SERIES = ("gospa_m", "gospa_localisation", "gospa_missed", "gospa_false", "ospa_m")


__all__ = ["NO_TRACK", "Association", "Gospa", "MetricsConfig", "TrackingScore",
           "TrackingStep", "associate", "distances", "fragmentations", "gospa",
           "identity_switches", "ospa", "score_step"]
