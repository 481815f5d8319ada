"""Drive a jet-mj Episode one planning step at a time and print what the team sees.

Run it from anywhere jet-mj is installed::

    python examples/step_by_step.py                     # paper-multi, 10 s, JET
    python examples/step_by_step.py --planner lawnmower --duration 3 --every 5

Each line is one planning step (``planner.dt_s``): the time, the detections of
that step's scans (and, from the simulator's truth, which OIs they come
from), the confirmed tracks, the expected number of OIs not yet
tracked, and each robot's role. Every ``--hold-every``-th step (0: never) the
plan is replaced by one that holds every robot where it believes it is, to
show that ``Episode.step(plan)`` takes a plan from outside.
"""

from __future__ import annotations

import argparse

from jet_mj import Episode
from jet_mj.planning.base import Plan, stay_reference
from jet_mj.scenario import load_scenario


def main() -> None:
    """Parse the options, step the episode, print one line per shown step."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-multi")
    parser.add_argument("--planner", default=None, help="a planner spec (default: the file's)")
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--every", type=int, default=10, help="print every Nth step")
    parser.add_argument("--hold-every", type=int, default=0,
                        help="replace the planner's plan every Nth step (0: never)")
    args = parser.parse_args()

    overrides = [f"duration_s={args.duration}"]
    if args.planner:
        overrides.append(f'planner.name="{args.planner}"')
    scenario = load_scenario(args.scenario, overrides)

    with Episode(scenario) as episode:
        snap = episode.reset(seed=args.seed)
        print(f"{episode.scenario.name}: {len(snap.robot_poses_est)} robots, "
              f"{len(snap.target_states_true)} OIs, planner {episode.planner.name}, "
              f"{episode.n_steps} steps of {episode.dt_s} s")
        k = 0
        while not episode.done:
            plan = None
            if args.hold_every and k % args.hold_every == args.hold_every - 1:
                poses = episode.belief.robot_poses()
                refs = tuple(stay_reference(p, episode.t_s) for p in poses)
                plan = Plan(references=refs, roles=("held",) * len(refs))
            snap = episode.step(plan)
            if k % args.every == 0 or episode.done:
                truth = sorted({d.source for d in snap.detections if d.source >= 0})
                tracks = ", ".join(f"#{t.id} ({t.mean[0]:+.1f}, {t.mean[1]:+.1f})"
                                   for t in snap.tracks) or "none"
                print(f"t={snap.t_s:5.1f} s  detections {len(snap.detections)} (true OIs "
                      f"{truth or '-'})  tracks {tracks}  "
                      f"untracked {snap.expected_untracked:.2f}  roles {list(snap.roles)}")
            k += 1
        m = episode.result().metrics
    print(f"done: {m['tracks_confirmed']} tracks confirmed, {m['track_losses']} lost, "
          f"horizon checks {m['horizon_checks']}, digest {m['digest']}")


if __name__ == "__main__":
    main()
