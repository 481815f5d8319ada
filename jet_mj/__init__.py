"""jet-mj: a MuJoCo physics-backed multi-robot testbed for JET (Joint Exploration and Tracking).

``jet_mj.Episode``, ``jet_mj.EpisodeResult`` and ``jet_mj.run_episode`` are
:mod:`jet_mj.episode`'s, loaded on first use (importing the package loads no MuJoCo).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_EPISODE_NAMES = ("Episode", "EpisodeResult", "run_episode")

if TYPE_CHECKING:
    from jet_mj.episode import Episode, EpisodeResult, run_episode


def __getattr__(name: str) -> Any:
    if name in _EPISODE_NAMES:
        from jet_mj import episode

        return getattr(episode, name)
    raise AttributeError(f"module 'jet_mj' has no attribute {name!r}")


__all__ = ["Episode", "EpisodeResult", "__version__", "run_episode"]
