"""The default ``treesway bake``: wall time of today's code and of a baseline side by side, split per stage.

Run from the repository root (the baseline is commit 21639a4, the start of issue 11):
    python benchmarks/bench_bake.py --baseline /work/wt/_base21639a4
    python benchmarks/bench_bake.py --baseline /work/wt/_base21639a4 --repeat 5 --split 2

What it prints:
- the wall time of ``python -m treesway bake -o TMP/tree.usda`` as a fresh process (what a user
  waits for), for each tree, interleaved so both see the same machine load; the median and the
  fastest of ``--repeat`` runs, and the ratio baseline / this tree. One untimed run of each first
  warms the numba cache, the file cache and the bytecode (so the figure is "after the first run's
  compile").
- the split per stage of one bake in each tree (median over ``--split`` instrumented runs): each
  stage's exclusive time (a stage nested in another is not counted twice), imports counted apart;
- ``treesway --help`` wall time in each tree;
- whether the two trees' files are byte-identical (they need not be: the USD carries the toolkit
  version; the check says what differs).

The split is measured by wrapping the functions of each stage in a child process (the wrappers find
them by dotted name, in the layout of either tree; a stage a tree has no function for is left out).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Modules a default bake imports: imported first (timed as "imports") so the stages below time work only.
_IMPORTS = ["numpy", "scipy.sparse", "scipy.linalg", "scipy.sparse.linalg", "numba", "pxr.Usd", "pxr.UsdSkel",
            "PIL.Image", "matplotlib", "matplotlib.figure", "matplotlib.backends.backend_agg",
            "treesway.cli", "treesway.pipeline", "treesway.config", "growth.species", "growth.weberpenn",
            "growth.turtle", "growth.nodes", "sway.model", "sway.integrate", "sway.auto", "sway.modal",
            "sway.contact_force", "sway.contact", "sway.wind", "export.usd", "export.tube", "export.texture",
            "export.material", "treesway.preview", "treesway.transaction"]

# (stage, candidate dotted names "module:attr" or "module:Class.method"); the first that exists is wrapped.
_STAGES = [
    ("growth: Weber-Penn expansion", ["growth.weberpenn:expand", "growth.species:expand"]),
    ("growth: turtle interpret", ["growth.turtle:interpret"]),
    ("growth: other (species, leaves)", ["growth.species:grow_preset"]),
    ("node placement", ["growth.nodes:place_nodes"]),
        ("build_model (inverse statics, first frequency)", ["sway.model:build_model"]),
    ("integrator set-up: modal eigen-solve", ["sway.modal:IntegratorModal.__init__",
                                              "sway.integrators.modal:IntegratorModal.__init__"]),
    ("integrator set-up: other", ["sway.auto:IntegratorAuto.__init__",
                                  "sway.integrators.auto:IntegratorAuto.__init__"]),
    ("contact forces", ["sway.contact_force:BranchContact.force", "sway.forces.contact:BranchContact.force"]),
    ("contact set-up", ["sway.contact_force:BranchContact.__init__", "sway.forces.contact:BranchContact.__init__"]),
    ("crossing report", ["sway.contact:crossing_summary"]),
    ("simulation (stepping)", ["sway.integrate:simulate", "sway.simulate:simulate"]),
    ("USD: mesh (tubes)", ["export.tube:MeshStyle.tube"]),
    ("USD: leaf cards", ["export.tube:MeshStyle.leaves"]),
    ("USD: textures + materials", ["export.texture:tree_textures", "export.material:define_tree_materials"]),
    ("USD: texture files", ["export.texture:TextureSet.write"]),
    ("USD: layer export (text)", ["export.usd:_export_layer"]),
    ("USD: joints, samples, other", ["export.usd:write_usd"]),
    ("preview picture", ["treesway.preview:render_preview"]),
    ("bake: other (settings, metadata, commit)", ["treesway.pipeline:bake_settings"]),
]

_CHILD = r'''
import importlib, json, sys, time
t_start = time.perf_counter()
imports, stages, out = json.loads(sys.argv[1]), json.loads(sys.argv[2]), sys.argv[3]
import treesway.cli  # (no numpy) the command line's process settings, as `python -m treesway` makes them
if hasattr(treesway.cli, "single_threaded_blas"):
    treesway.cli.single_threaded_blas()
for name in imports:
    try:
        importlib.import_module(name)
    except ImportError:
        pass
t_imports = time.perf_counter() - t_start
import functools
spent = {}
stack = []

def wrap(owner, attr, label):
    fn = owner.__dict__[attr] if isinstance(owner, type) else getattr(owner, attr)
    @functools.wraps(fn)
    def timed(*a, **k):
        stack.append(0.0)
        t0 = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            dt = time.perf_counter() - t0
            inner = stack.pop()
            spent[label] = spent.get(label, 0.0) + dt - inner
            if stack:
                stack[-1] += dt
    setattr(owner, attr, timed)

found = []
for label, names in stages:
    for dotted in names:
        mod, _, attr = dotted.partition(":")
        try:
            owner = importlib.import_module(mod)
        except ImportError:
            continue
        parts = attr.split(".")
        for p in parts[:-1]:
            owner = getattr(owner, p, None)
        if owner is None or not hasattr(owner, parts[-1]):
            continue
        if isinstance(owner, type) and parts[-1] not in owner.__dict__:
            continue
        wrap(owner, parts[-1], label)
        found.append(label)
        break
# functions imported by name into other modules before the wrapping: point them at the wrappers too
for m in list(sys.modules.values()):
    for label, names in stages:
        for dotted in names:
            mod, _, attr = dotted.partition(":")
            if "." in attr or mod not in sys.modules or m is None or m is sys.modules[mod]:
                continue
            new = getattr(sys.modules[mod], attr, None)
            old = getattr(m, attr, None)
            if old is not None and new is not None and getattr(new, "__wrapped__", None) is old:
                setattr(m, attr, new)
from treesway.cli import main
t0 = time.perf_counter()
rc = main(["bake", "-o", out])
t_main = time.perf_counter() - t0
json.dump({"rc": rc, "imports": t_imports, "main": t_main, "stages": spent, "found": found,
           "process": time.perf_counter() - t_start}, sys.stderr)
'''


def _env(root: Path) -> dict:
    return dict(os.environ, PYTHONPATH=str(root))


def bake_once(root: Path, out: Path) -> float:
    """Wall seconds of one fresh ``python -m treesway bake -o OUT`` in ``root``."""
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "treesway", "bake", "-o", str(out)], cwd=root, env=_env(root),
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"bake in {root} failed ({r.returncode}): {r.stderr.strip()[-2000:]}")
    return wall


def help_once(root: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "treesway", "--help"], cwd=root, env=_env(root), stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t0


def split_once(root: Path, out: Path) -> dict:
    """One instrumented bake in a child process: {"imports", "main", "stages": {label: s}, ...}."""
    out.parent.mkdir(parents=True, exist_ok=True)
    r = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(_IMPORTS), json.dumps(_STAGES), str(out)],
                       cwd=root, env=_env(root), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if r.returncode != 0:
        raise SystemExit(f"instrumented bake in {root} failed: {r.stderr.strip()[-2000:]}")
    return json.loads(r.stderr.strip().splitlines()[-1])


def _median_split(runs: list[dict]) -> dict:
    labels = {k for r in runs for k in r["stages"]}
    return {
        "imports": statistics.median(r["imports"] for r in runs),
        "main": statistics.median(r["main"] for r in runs),
        "stages": {k: statistics.median(r["stages"].get(k, 0.0) for r in runs) for k in labels},
    }


def _same_files(a: Path, b: Path) -> str:
    """Which of the bake's outputs are byte-identical between two folders."""
    parts = []
    for name in ("tree.usda", "tree.png"):
        x, y = a / name, b / name
        parts.append(f"{name} {'identical' if x.read_bytes() == y.read_bytes() else 'differs'}")
    ta, tb = sorted((a / "tree_textures").iterdir()), sorted((b / "tree_textures").iterdir())
    same = [p.name for p in ta] == [p.name for p in tb] and all(p.read_bytes() == q.read_bytes() for p, q in zip(ta, tb))
    parts.append(f"textures {'identical' if same else 'differ'}")
    return ", ".join(parts)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline", type=Path, help="a checkout of the baseline (e.g. /work/wt/_base21639a4)")
    p.add_argument("--repeat", type=int, default=3, help="timed bakes per tree (median and fastest printed)")
    p.add_argument("--split", type=int, default=1, help="instrumented bakes per tree for the split per stage")
    p.add_argument("--help-repeat", type=int, default=7, help="timed `treesway --help` runs per tree")
    a = p.parse_args()
    roots = {"this tree": ROOT}
    if a.baseline:
        roots = {"baseline": a.baseline.resolve(), **roots}
    with tempfile.TemporaryDirectory(prefix="bench_bake.") as tmp:
        out = Path(tmp) / "out"  # every bake writes the same path (the settings, so the file, name it)
        out.mkdir()
        keep = {k: Path(tmp) / k.replace(" ", "_") for k in roots}

        def bake_and_keep(name: str) -> float:
            wall = bake_once(roots[name], out / "tree.usda")
            if keep[name].exists():
                shutil.rmtree(keep[name])
            shutil.copytree(out, keep[name])
            return wall

        for name in roots:  # warm: numba cache, bytecode, file cache
            bake_once(roots[name], out / "tree.usda")
        walls: dict[str, list[float]] = {k: [] for k in roots}
        helps: dict[str, list[float]] = {k: [] for k in roots}
        splits: dict[str, list[dict]] = {k: [] for k in roots}
        for _ in range(a.repeat):
            for name in roots:
                walls[name].append(bake_and_keep(name))
        for _ in range(a.split):
            for name, root in roots.items():
                splits[name].append(split_once(root, Path(tmp) / "split" / "tree.usda"))
        for _ in range(a.help_repeat):
            for name, root in roots.items():
                helps[name].append(help_once(root))
        same = _same_files(keep["baseline"], keep["this tree"]) if a.baseline else ""
        # the same settings twice in this tree: the files must be byte-identical
        bake_once(ROOT, out / "tree.usda")
        repeat_same = _same_files(keep["this tree"], out)
    load = os.getloadavg()[0]
    print(f"default `treesway bake` (lombardy_poplar, 4 s at 24 fps, auto integrator): {a.repeat} timed runs each, "
          f"interleaved, after one warm-up run (numba cache filled); load average {load:.1f} on {os.cpu_count()} cores")
    med = {k: statistics.median(v) for k, v in walls.items()}
    for name, v in walls.items():
        print(f"  {name:10s} wall median {med[name]:6.2f} s, fastest {min(v):6.2f} s   ({roots[name]})")
    if a.baseline:
        print(f"  ratio baseline / this tree: {med['baseline'] / med['this tree']:.2f}x on the median, "
              f"{min(walls['baseline']) / min(walls['this tree']):.2f}x on the fastest (target >= 2x)")
    print()
    med_split = {k: _median_split(v) for k, v in splits.items()}
    labels = [s for s, _ in _STAGES]
    names = list(roots)
    print(f"split per stage of one instrumented bake (exclusive seconds, median of {a.split}):")
    print("  " + f"{'stage':42s}" + "".join(f"{n:>12s}" for n in names))
    print("  " + f"{'imports (all modules a bake uses)':42s}" + "".join(f"{med_split[n]['imports']:12.3f}" for n in names))
    for label in labels:
        vals = [med_split[n]["stages"].get(label) for n in names]
        if all(v is None for v in vals):
            continue
        print("  " + f"{label:42s}" + "".join(f"{v:12.3f}" if v is not None else f"{'-':>12s}" for v in vals))
    for n in names:
        m = med_split[n]
        staged = sum(m["stages"].values())
        m["rest"] = m["main"] - staged
    print("  " + f"{'CLI, settings, untimed rest':42s}" + "".join(f"{med_split[n]['rest']:12.3f}" for n in names))
    print("  " + f"{'total (imports + bake)':42s}" + "".join(f"{med_split[n]['imports'] + med_split[n]['main']:12.3f}"
                                                         for n in names))
    print()
    hmed = {k: statistics.median(v) for k, v in helps.items()}
    print(f"`treesway --help` ({a.help_repeat} runs each, target < 0.15 s): "
          + ", ".join(f"{k} median {hmed[k]:.3f} s (fastest {min(helps[k]):.3f} s)" for k in names))
    if same:
        print(f"files, baseline vs this tree: {same}")
    print(f"files, this tree twice: {repeat_same}")


if __name__ == "__main__":
    main()
