"""Regenerate the bundled sample recordings, their truth and their golden reports.

    python sample_data/generate.py            # recordings, configs, truth.json and goldens
    python sample_data/generate.py --goldens  # only re-run cgi on the recordings (goldens)

Every recording ``<stem>.<ext>`` has its tool config ``<stem>.yaml`` beside it (found by
``cgi infer`` automatically), its truth entry in ``truth.json`` (``docs/format.md``) and
its expected report ``expected/<stem>.json`` (what ``tests/test_sample_data.py`` compares
``cgi infer`` against). Recordings are simulated (``cgi_infer.core.sim``) with fixed
seeds; rates are reduced (mocap 100 Hz, F/T 200 Hz) to keep the folder small.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

# stem -> (interactions, tool, format, seed)
SAMPLES: dict[str, tuple[list[str], str, str, int]] = {
    "fixed_point": (["fixed_point"], "instrumented_tongs", "mcap", 11),
    "point_on_plane": (["point_on_plane"], "instrumented_tongs", "mcap", 12),
    "concentric_cylinder": (["concentric_cylinder"], "instrumented_tongs", "mcap", 13),
    "planar": (["planar"], "instrumented_tongs", "mcap", 14),
    "prismatic": (["prismatic"], "instrumented_tongs", "mcap", 15),
    "axial_rotation": (["axial_rotation"], "instrumented_tongs", "mcap", 16),
    "tongs_demo": (["axial_rotation", "prismatic", "point_on_plane"], "instrumented_tongs",
                   "mcap", 21),
    "sabre_demo": (["prismatic", "concentric_cylinder", "planar"], "constraint_sabre", "mcap",
                   22),
    "hinge_ros1": (["axial_rotation"], "instrumented_tongs", "ros1bag", 31),
    "eraser_wide": (["planar"], "constraint_sabre", "csv", 32),
}

MOCAP_HZ = 100.0
FT_HZ = 200.0


def recording_file(stem: str, fmt: str) -> Path:
    from cgi_infer.io.demonstrations import recording_path

    return recording_path(HERE, stem, fmt)


def generate_recordings() -> list[dict[str, object]]:
    from cgi_infer.core.sim import SimulationOptions
    from cgi_infer.core.sim.demonstration import simulate_demonstration
    from cgi_infer.io.demonstrations import write_demonstration

    options = replace(SimulationOptions(), rate_hz=MOCAP_HZ)
    truth = []
    for stem, (types, tool, fmt, seed) in SAMPLES.items():
        demo = simulate_demonstration(
            types, np.random.default_rng(seed), tool=tool, options=options, ft_rate_hz=FT_HZ,
            idle_s=(0.8, 1.2), free_space_s=(1.5, 2.0), interaction_s=(3.5, 4.5),
        )
        path = write_demonstration(demo, HERE, stem, fmt)
        truth.append(demo.truth_entry(path.name, f"{stem}.yaml"))
        print(f"wrote {path.name} ({path.stat().st_size / 1024:.0f} KiB)", file=sys.stderr)
    (HERE / "truth.json").write_text(json.dumps(truth, indent=2) + "\n", encoding="utf-8")
    return truth


def generate_goldens() -> None:
    from cgi_infer.api import infer

    expected = HERE / "expected"
    if expected.exists():
        shutil.rmtree(expected)
    expected.mkdir()
    for stem, (_, _, fmt, _) in SAMPLES.items():
        path = recording_file(stem, fmt)
        report = infer(path)
        # Paths relative to this folder, so goldens do not depend on where it lies.
        doc = report.to_dict()
        doc["recording"] = path.name
        doc["config"] = f"{stem}.yaml"
        (expected / f"{stem}.json").write_text(json.dumps(doc, indent=2) + "\n",
                                               encoding="utf-8")
        kinds = ", ".join(s.constraint for s in report.segments)
        print(f"expected/{stem}.json: {kinds}", file=sys.stderr)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--goldens", action="store_true", help="Only regenerate the goldens.")
    args = parser.parse_args()
    if not args.goldens:
        generate_recordings()
    generate_goldens()


if __name__ == "__main__":
    main()
