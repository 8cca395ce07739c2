"""The layout of issue 11: one registry without import side effects, the old import paths kept,
and the reference code apart from the production path."""

import ast
import subprocess
import sys
from pathlib import Path

import sway

ROOT = Path(__file__).resolve().parents[2]


def test_the_registry_names_every_integrator_without_importing_one():
    # sway/registry.py run on its own (not through the sway package, which imports the integrators)
    code = ("import importlib.util, sys; spec = importlib.util.spec_from_file_location('reg', 'sway/registry.py'); "
            "r = importlib.util.module_from_spec(spec); spec.loader.exec_module(r); names = r.integrator_names(); "
            "print(names, sorted(m for m in sys.modules if m.startswith('sway'))); "
            "print(r.integrator_class('modal').__module__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True,
                         env={"PYTHONPATH": str(ROOT), "PATH": ""}).stdout.split("\n")
    assert out[0] == "['auto', 'implicit', 'modal', 'symplectic-euler', 'verlet'] []"
    assert out[1] == "sway.integrators.modal"  # imported on first use by name


def test_no_integrator_registers_itself():
    for path in sorted((ROOT / "sway").rglob("*.py")):
        if path.name == "registry.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", "")) == \
                    "register_integrator":
                raise AssertionError(f"{path.relative_to(ROOT)} registers an integrator at import")


def test_old_import_paths_are_the_moved_modules():
    import sway.auto
    import sway.beam
    import sway.contact
    import sway.contact_force
    import sway.integrate
    import sway.integrators.auto
    import sway.integrators.modal
    import sway.modal
    import sway.model_loop
    import sway.reference.beam
    import sway.reference.model_loop
    import sway.torsion
    from sway.simulate import simulate

    assert sway.modal is sway.integrators.modal and sway.auto is sway.integrators.auto
    assert sway.beam is sway.reference.beam and sway.model_loop is sway.reference.model_loop
    assert sway.torsion is sway.forces.torsion and sway.contact is sway.forces.contact_detect
    assert sway.contact_force is sway.forces.contact
    # ``sway.simulate`` is the function (as before); the module is sys.modules["sway.simulate"]
    assert sway.integrate.simulate is simulate is sway.simulate is sys.modules["sway.simulate"].simulate


def test_production_code_does_not_import_the_reference():
    for path in sorted((ROOT / "sway").rglob("*.py")):
        if "reference" in path.parts or path.name in ("beam.py", "model_loop.py"):
            continue  # the reference itself and its old-path aliases
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            assert not any(n.startswith("sway.reference") for n in names), f"{path.relative_to(ROOT)} imports {names}"
