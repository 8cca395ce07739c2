"""`treesway bench --quick`: both charts, the CSVs and the table, and the stability facts they show."""

import csv
import math

import numpy as np
import pytest

from growth.nodes import cantilever
from sway.material import Material
from sway.model import build_model
from treesway.bench import measure_frequency, measure_stability_boundary, pareto_front, run_bench


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    lines = []
    result = run_bench(out, quick=True, progress=lines.append)
    return out, result, lines


def test_quick_bench_writes_both_charts_csv_and_table(quick):
    out, result, lines = quick
    for name in ("speed_vs_accuracy.png", "stability_map.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and 5_000 < len(data) < 400_000
    with open(out / "speed_vs_accuracy.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(result.rows) > 10
    methods = {r["method"] for r in rows if r["status"] == "ok"}
    assert {"implicit", "modal", "symplectic-euler"} <= methods
    assert {r["metric"] for r in rows} == {"f1", "trajectory"}
    for r in rows:
        if r["status"] == "ok":
            assert math.isfinite(float(r["error"])) and float(r["wall_per_simulated_s"]) > 0
    table = (out / "bench_table.txt").read_text()
    assert table == result.table and "stability boundary" in table and "modal" in table
    assert lines and "quick" in lines[0]


def test_semi_implicit_euler_boundary_within_15_percent_of_prediction(quick):
    _, result, _ = quick
    se = [b for b in result.boundaries if b.method == "symplectic-euler"]
    assert se
    for b in se:
        assert abs(b.measured / b.predicted - 1.0) <= 0.15


def test_stability_map_shows_literal_failing_and_implicit_holding(quick):
    _, result, _ = quick
    literal = [p for p in result.stability if p.method == "literal"]
    assert literal and not any(p.stable for p in literal)  # diverges at every step, even 0.5 x the limit
    implicit = [p for p in result.stability if p.method == "implicit"]
    assert implicit and all(p.stable for p in implicit)
    se = [p for p in result.stability if p.method == "symplectic-euler"]
    assert all(p.stable for p in se if p.dt < 0.9 * p.predicted_limit)
    assert not any(p.stable for p in se if p.dt > 1.1 * p.predicted_limit)


def test_modal_is_cheapest_at_the_frame_step_and_accurate_on_f1(quick):
    _, result, _ = quick
    f1 = [r for r in result.rows if r.metric == "f1" and r.status == "ok"]
    modal = [r for r in f1 if r.method == "modal"]
    others = [r for r in f1 if r.method != "modal"]
    assert min(r.wall_per_second for r in modal) < min(r.wall_per_second for r in others)
    # the modal f1 error is the node model's own spatial error: below 1 % with 13 nodes
    assert min(r.error for r in modal if r.node_count == 13) < 0.01


def test_measure_frequency_from_few_samples():
    dt = 1 / 24
    t = np.arange(60) * dt
    x = np.exp(-0.3 * t) * np.cos(2 * np.pi * 10.4 * t + 0.4)  # 2.3 samples per period
    assert measure_frequency(x, dt) == pytest.approx(10.4, rel=1e-9)  # the damped frequency itself
    with pytest.raises(ValueError):
        measure_frequency(np.zeros(3), dt)


def test_pareto_front():
    pts = [(1.0, 0.5), (2.0, 0.1), (3.0, 0.2), (0.5, 0.9), (4.0, 0.01)]
    assert pareto_front(pts) == [3, 0, 1, 4]


def test_boundary_of_a_stiffer_rod_is_shorter():
    soft = build_model(cantilever(segment_count=4), Material(youngs_modulus=10e9, density=700.0), gravity=False)
    stiff = build_model(cantilever(segment_count=4), Material(youngs_modulus=40e9, density=700.0), gravity=False)
    m_soft, p_soft = measure_stability_boundary(soft, "symplectic-euler", steps=300)
    m_stiff, p_stiff = measure_stability_boundary(stiff, "symplectic-euler", steps=300)
    assert m_stiff == pytest.approx(m_soft / 2, rel=0.05)  # omega_max ~ sqrt(E)
    assert p_stiff == pytest.approx(p_soft / 2, rel=1e-6)
