"""The one-call pipeline from Python: grow a preset, sway it in a gust, write USD and pictures.

Run: python samples/bake_in_python.py   (writes poplar.usda, poplar.png and poplar.gif here)
"""

import os

from export.usd import write_usd
from treesway.pipeline import grow_tree, simulate_tree
from treesway.preview import render_gif, render_preview

QUICK = os.environ.get("TREESWAY_SAMPLE_QUICK") == "1"  # the test suite runs every sample short

tree = grow_tree("poplar", placement={"max_segment_length": 1.0})  # [m]
motion = simulate_tree(tree, wind="gust", wind_options={"speed": 8.0, "stop": 2.0, "direction": 90.0},
                       duration=0.25 if QUICK else 4.0, frame_rate=24.0)
motion.raise_for_status()  # a diverged run raises here, with a message saying what to try
report = write_usd("poplar.usda", motion, metadata={"sample": "bake_in_python"})
render_preview(motion, "poplar.png")
render_gif(motion, "poplar.gif")
print(f"{tree.node_count} nodes, {motion.frame_count} frames; wrote poplar.usda ({report.bytes_written} bytes), "
      "poplar.png, poplar.gif")
