"""The parts of ``scripts/upgrade-deps``'s report that run inside a venv.

``lock-diff OLD NEW``
    The packages a new lock moves, adds or removes.
``lifted-bounds PYPROJECT``
    uv overrides that drop the upper bounds of the project's dependencies, so a
    re-resolution can reach releases past the tested ranges.
``probe DIR``
    In the running venv: the numerical environment, the metrics digests of the
    bundled scenarios, the bench episode's reference check and one overhead video
    frame, written to ``DIR/probe.json`` and ``DIR/frame.png``.
``compare LOCKED NEW``
    Two probes side by side: what moved.
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

# (scenario, duration s): short enough for a minute per venv, long enough to plan and track.
DIGEST_RUNS: tuple[tuple[str, float], ...] = (
    ("paper-multi", 10.0), ("faults-demo", 10.0), ("paper-single", 10.0))
FRAME_AT_S = 2.0


def _pins(lock: Path) -> dict[str, str]:
    pins = {}
    for line in lock.read_text().splitlines():
        m = re.match(r"^([A-Za-z0-9_.\-]+)==([^\s\\;]+)", line)
        if m:
            pins[m.group(1).lower()] = m.group(2)
    return pins


def lock_diff(old: Path, new: Path) -> int:
    a, b = _pins(old), _pins(new)
    moved = [f"  {k}: {a[k]} -> {b[k]}" for k in sorted(a.keys() & b.keys()) if a[k] != b[k]]
    added = [f"  {k}: (new) {b[k]}" for k in sorted(b.keys() - a.keys())]
    removed = [f"  {k}: {a[k]} (dropped)" for k in sorted(a.keys() - b.keys())]
    lines = moved + added + removed
    print(f"packages, locked -> new ({len(lines)} of {len(b)} moved):")
    print("\n".join(lines) if lines else "  (none: the lock is current)")
    return 0


def lifted_bounds(pyproject: Path) -> int:
    import tomllib

    project = tomllib.loads(pyproject.read_text())["project"]
    deps = list(project["dependencies"])
    for extra in project.get("optional-dependencies", {}).values():
        deps += extra
    for dep in deps:
        if "<" in dep:
            name = re.match(r"^[A-Za-z0-9_.\-\[\]]+", dep).group(0)
            lower = [c for c in dep[len(name):].split(",") if c.strip().startswith(">")]
            print(name + ",".join(c.strip() for c in lower))
    return 0


def probe(out: Path) -> int:
    import numpy as np

    from jet_mj.bench import REFERENCE_OVERRIDES, reference_digest
    from jet_mj.environment import numerical_environment
    from jet_mj.episode import run_episode, spawn_rngs
    from jet_mj.record.video import VideoParams, VideoRecorder
    from jet_mj.scenario import load_scenario, resolve

    def scenario(name: str, overrides: list[str]):
        s = load_scenario(name, overrides)
        return resolve(s, spawn_rngs(s.seed)["scenario"])

    out.mkdir(parents=True, exist_ok=True)
    doc: dict = {"environment": numerical_environment(), "digests": {}}
    for name, duration in DIGEST_RUNS:
        m = run_episode(scenario(name, [f"duration_s={duration}"])).metrics
        doc["digests"][f"{name} {duration:g} s"] = m["digest"]
    m = run_episode(scenario("paper-multi", ["duration_s=1.0", *REFERENCE_OVERRIDES])).metrics
    reference, difference = reference_digest(1.0)
    doc["bench_reference"] = {"digest": m["digest"],
                              "reference": reference, "environment_difference": difference}
    frames: list = []
    s = scenario("paper-multi", [f"duration_s={FRAME_AT_S}"])
    video = VideoRecorder(out / "clip.mp4", s, VideoParams(width=960, height=540,
                                                           progress=False),
                          on_frame=lambda t, f: frames.append(f.copy()))
    run_episode(s, recorders=[video])
    video.close()
    import imageio.v3 as iio

    iio.imwrite(out / "frame.png", np.asarray(frames[-1]))
    (out / "probe.json").write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
    return 0


def compare(locked: Path, new: Path) -> int:
    import imageio.v3 as iio
    import numpy as np

    from jet_mj.environment import environment_difference

    a = json.loads((locked / "probe.json").read_text())
    b = json.loads((new / "probe.json").read_text())
    diff = environment_difference(a["environment"], b["environment"])
    print("numerical environment: " + ("unchanged" if diff is None
                                       else diff.replace("made on", "locked", 1)
                                       .replace("running", "new", 1)))
    print("metrics digests, locked -> new:")
    for key, before in a["digests"].items():
        after = b["digests"].get(key)
        print(f"  {key}: {before} -> {after}" + ("  (same)" if after == before else "  MOVED"))
    ref = b["bench_reference"]
    if ref["reference"] is None:
        print(f"bench reference, new set: no reference digest for this environment "
              f"({ref['environment_difference']}); the 1 s episode gives {ref['digest']}")
    else:
        same = ref["digest"] == ref["reference"]
        print(f"bench reference, new set: {ref['digest']} "
              f"{'equals' if same else 'DIFFERS FROM'} the reference {ref['reference']}")
    fa = iio.imread(locked / "frame.png").astype(int)
    fb = iio.imread(new / "frame.png").astype(int)
    if fa.shape != fb.shape:
        print(f"video frame at {FRAME_AT_S:g} s: sizes differ {fa.shape} -> {fb.shape}")
    else:
        d = np.abs(fa - fb).max(axis=-1)
        print(f"video frame at {FRAME_AT_S:g} s: {100 * (d > 16).mean():.2f} % of pixels "
              f"differ by more than 16 levels (max {d.max()}); look at "
              f"{locked / 'frame.png'} and {new / 'frame.png'}")
    return 0


def main(argv: list[str]) -> int:
    if len(argv) == 3 and argv[0] == "lock-diff":
        return lock_diff(Path(argv[1]), Path(argv[2]))
    if len(argv) == 2 and argv[0] == "lifted-bounds":
        return lifted_bounds(Path(argv[1]))
    if len(argv) == 2 and argv[0] == "probe":
        return probe(Path(argv[1]))
    if len(argv) == 3 and argv[0] == "compare":
        return compare(Path(argv[1]), Path(argv[2]))
    print("usage: upgrade_report.py lock-diff OLD NEW | lifted-bounds PYPROJECT | probe DIR | "
          "compare LOCKED NEW",
          file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
