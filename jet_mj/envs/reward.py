"""The reward: a weighted count of what happened in one step.

One team reward per step (every PettingZoo agent gets the same)::

    r = horizon_check * checks_met + discovery * discoveries
        - track_loss * losses - contact * contact_s

- ``checks_met``: at every horizon instant ``t = kT`` (``T = planner.horizon_s``,
  ``k >= 1``, the instants of the metrics' horizon checks), the confirmed tracks
  whose OI some robot detects in that step's scan. The metrics check the
  planner's assigned robot; a policy assigns none, so the team's detection counts.
- ``discoveries``: OIs tracked for the first time in the episode (a newly
  confirmed track whose nearest true OI at confirmation had no track before).
- ``losses``: confirmed tracks that stopped being confirmed in the step (lost,
  or merged into another track).
- ``contact_s``: robot-seconds of contact with an OI or another robot over the
  step's control ticks (two robots touching for 0.1 s give 0.2 s).

The reward reads the truth (which OI a detection and a track belong to, the
contacts); the observation never does.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from jet_mj.record.snapshot import StepSnapshot


@dataclass(frozen=True, kw_only=True)
class RewardWeights:
    """Weights of the reward terms (the module docstring); each is >= 0.

    Attributes
    ----------
    horizon_check : per horizon check met.
    discovery : per OI tracked for the first time.
    track_loss : subtracted per confirmed track lost.
    contact : subtracted per robot-second of contact.
    """

    horizon_check: float = 1.0
    discovery: float = 1.0
    track_loss: float = 1.0
    contact: float = 1.0

    def __post_init__(self) -> None:
        for name in ("horizon_check", "discovery", "track_loss", "contact"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value >= 0):
                raise ValueError(f"RewardWeights.{name} = {value!r}: must be a finite "
                                 "number >= 0")


@dataclass(frozen=True, kw_only=True)
class StepEvents:
    """What one step counted (the reward terms before weighting)."""

    checks_met: int = 0
    discoveries: int = 0
    losses: int = 0
    contact_s: float = 0.0

    def reward(self, w: RewardWeights) -> float:
        """The weighted sum of the module docstring."""
        return float(w.horizon_check * self.checks_met + w.discovery * self.discoveries
                     - w.track_loss * self.losses - w.contact * self.contact_s)


class EventCounter:
    """Counts the reward's events; also an episode recorder (for the contacts).

    Parameters
    ----------
    horizon_steps : planning steps per horizon ``T``.
    control_dt_s : the control tick, s (the contact time of one tick).
    """

    def __init__(self, horizon_steps: int, control_dt_s: float) -> None:
        self._horizon_steps = max(int(horizon_steps), 1)
        self._control_dt = float(control_dt_s)
        self.reset()

    def reset(self) -> None:
        """Forget the episode."""
        self._k = 0
        self._track_oi: dict[int, int] = {}
        self._discovered: set[int] = set()
        self._contact_s = 0.0

    def start(self, snap: StepSnapshot) -> None:
        """Take the tracks of the t = 0 snapshot (initially tracked OIs) as known, unrewarded."""
        truth = np.asarray(snap.target_states_true, dtype=float).reshape(-1, 4)[:, :2]
        for track in snap.tracks:
            if len(truth):
                j = int(np.argmin(np.hypot(*(truth - np.asarray(track.mean)[:2]).T)))
                self._track_oi[track.id] = j
                self._discovered.add(j)

    # -- the recorder protocol of jet_mj.record.snapshot.Recorder ------------------

    def log_step(self, snapshot: StepSnapshot) -> None:
        """Nothing: the env hands the step's snapshot to :meth:`count`."""

    def on_tick(self, world: Any, t_s: float) -> None:
        """Add this tick's contacts."""
        touch_oi, touch_robot = world.body_contacts()
        self._contact_s += self._control_dt * int(np.count_nonzero(touch_oi | touch_robot))

    def close(self) -> None:
        """Nothing to write."""

    def abort(self) -> None:
        """Nothing to drop."""

    # -- counting ------------------------------------------------------------------

    def count(self, snap: StepSnapshot) -> StepEvents:
        """The events of the step whose snapshot is ``snap`` (call once per step, in order)."""
        truth = np.asarray(snap.target_states_true, dtype=float).reshape(-1, 4)[:, :2]
        ids = {t.id for t in snap.tracks}
        losses = len(set(self._track_oi) - ids)
        discoveries = 0
        for track in snap.tracks:
            if track.id in self._track_oi or not len(truth):
                continue
            j = int(np.argmin(np.hypot(*(truth - np.asarray(track.mean)[:2]).T)))
            self._track_oi[track.id] = j
            if j not in self._discovered:
                self._discovered.add(j)
                discoveries += 1
        self._track_oi = {tid: j for tid, j in self._track_oi.items() if tid in ids}
        checks = 0
        if self._k > 0 and self._k % self._horizon_steps == 0:
            seen = {d.source for d in snap.detections if d.source >= 0}
            checks = sum(1 for tid in ids if self._track_oi.get(tid) in seen)
        self._k += 1
        contact, self._contact_s = self._contact_s, 0.0
        return StepEvents(checks_met=checks, discoveries=discoveries, losses=losses,
                          contact_s=contact)
