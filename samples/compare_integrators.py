"""Same tree, same gust, every integrator: wall time and tip error against a small-step reference.

Run: python samples/compare_integrators.py   (prints a table; writes nothing)
"""

import os
import time
from pathlib import Path

import numpy as np

from sway import WindGust, build_model, integrator_names, simulate
from treesway.pipeline import grow_tree

QUICK = os.environ.get("TREESWAY_SAMPLE_QUICK") == "1"
duration = 0.2 if QUICK else 3.0
reference_step = 5e-4 if QUICK else 1e-4  # [s]

tree = grow_tree(str(Path(__file__).with_name("sapling.rules")))   # a custom rule file, 43 nodes
model = build_model(tree)
wind = WindGust(speed=9.0, direction=(1.0, 0.0, 0.0), stop=duration / 2, ramp=0.1)   # [m/s], [s]
tips = np.flatnonzero(tree.node_child_count == 0)
reference = simulate(model, wind, integrator="implicit", duration=duration, dt=reference_step).raise_for_status()
amplitude = np.abs(reference.displacement()[:, tips]).max()
print(f"{tree.node_count} nodes, {duration:g} s of gust; tip sway {amplitude * 100:.2f} cm "
      f"(reference: implicit, dt = {reference_step * 1e3:g} ms)")
print(f"{'integrator':<18} {'wall [s]':>9} {'step [ms]':>10} {'tip error / sway':>17}")
for name in integrator_names():
    t0 = time.perf_counter()
    motion = simulate(model, wind, integrator=name, duration=duration,
                      integrator_options={"frame_rate": 24.0} if name == "modal" else None)
    wall = time.perf_counter() - t0
    if not motion.ok:
        print(f"{name:<18} {wall:9.3f} {'':>10} diverged: {motion.message[:60]}")
        continue
    error = np.abs(motion.frame_position[:, tips] - reference.frame_position[:, tips]).max() / amplitude
    step = motion.settings.get("dt") or float("nan")
    print(f"{name:<18} {wall:9.3f} {step * 1e3:10.3f} {error:17.2%}")
