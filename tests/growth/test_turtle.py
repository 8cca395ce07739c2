"""The 3D turtle: sign conventions, branches, widths, leaves, tropism, and Honda's tree (ABOP Fig. 2.6a)."""

import math

import numpy as np
import pytest

from growth.skeleton import TurtleSettings
from growth.turtle import LEAF_ELLIPSE_AREA_FACTOR, interpret
from growth.word import Module


def word(text_modules):
    """Build a word from (symbol, *params) tuples."""
    return [Module(m[0], tuple(float(v) for v in m[1:])) for m in text_modules]


def tip(modules, **settings):
    sk = interpret(word(modules), TurtleSettings(**settings))
    return sk.point_position[-1]


# -- sign conventions (documented in growth.turtle's docstring) --------------------------------------


@pytest.mark.parametrize(
    "turn, expected",
    [
        (("+", 90), (-1, 0, 0)),  # +: H toward L = (-1, 0, 0)
        (("-", 90), (1, 0, 0)),
        (("&", 90), (0, 1, 0)),  # &: pitch down, H toward -U = (0, 1, 0)
        (("^", 90), (0, -1, 0)),
    ],
)
def test_turn_signs_from_the_default_frame(turn, expected):
    np.testing.assert_allclose(tip([turn, ("F", 1)]), expected, atol=1e-12)


def test_roll_signs():
    # \(90) sends L to the old U = (0,-1,0), so a following + turns toward -Y
    np.testing.assert_allclose(tip([("\\", 90), ("+", 90), ("F", 1)]), (0, -1, 0), atol=1e-12)
    # /(90) sends L to -U = (0,1,0)
    np.testing.assert_allclose(tip([("/", 90), ("+", 90), ("F", 1)]), (0, 1, 0), atol=1e-12)
    # roll then pitch: \(90) makes U = (1,0,0), & pitches toward -U
    np.testing.assert_allclose(tip([("\\", 90), ("&", 90), ("F", 1)]), (-1, 0, 0), atol=1e-12)


def test_default_step_and_angle_and_degrees_in_word():
    s = dict(step=0.5, angle=math.radians(30))
    np.testing.assert_allclose(tip([("+",), ("F",)], **s), 0.5 * np.array([-math.sin(math.radians(30)), 0, math.cos(math.radians(30))]), atol=1e-12)
    np.testing.assert_allclose(tip([("+", 30), ("F", 0.5)], **s), tip([("+",), ("F",)], **s), atol=1e-12)


def test_turn_around_and_dollar():
    sk = interpret(word([("F", 1), ("|",), ("F", 2)]))
    np.testing.assert_allclose(sk.point_position[-1], (0, 0, -1), atol=1e-12)
    # after pitching and rolling, $ makes L horizontal and U point upward
    w = word([("&", 60), ("\\", 40), ("$",), ("+", 90), ("F", 1)])
    p = interpret(w).point_position[-1]
    assert abs(p[2]) < 1e-12  # + turned H toward a horizontal L
    # U after $ has a non-negative Z: ^ (toward +U) raises the tip
    up = interpret(word([("&", 60), ("\\", 40), ("$",), ("^", 10), ("F", 1)])).point_position[-1]
    flat = interpret(word([("&", 60), ("\\", 40), ("$",), ("F", 1)])).point_position[-1]
    assert up[2] > flat[2]


def test_custom_start_frame():
    p = tip([("+", 90), ("F", 1)], heading=(1, 0, 0), left=(0, 1, 0))
    np.testing.assert_allclose(p, (0, 1, 0), atol=1e-12)
    with pytest.raises(ValueError, match="parallel"):
        interpret(word([("F",)]), TurtleSettings(heading=(0, 0, 1), left=(0, 0, 2)))


# -- structure ---------------------------------------------------------------------------------------


def test_branches_orders_and_parents():
    # F [ + F F ] [ [ - F ] F ] F
    w = word([("F", 1), ("[",), ("+", 30), ("F", 1), ("F", 1), ("]",), ("[",), ("[",), ("-", 30), ("F", 1),
              ("]",), ("F", 1), ("]",), ("F", 1)])
    sk = interpret(w)
    assert sk.point_count == 7
    np.testing.assert_array_equal(sk.point_parent, [-1, 0, 1, 2, 1, 1, 1])
    np.testing.assert_array_equal(sk.point_branch, [0, 0, 1, 1, 2, 3, 0])
    np.testing.assert_array_equal(sk.point_order, [0, 0, 1, 1, 1, 1, 0])
    np.testing.assert_allclose(sk.point_position[6], (0, 0, 2), atol=1e-12)  # state restored by ]


def test_nested_order_and_unknown_symbols_ignored():
    w = word([("A", 3), ("F", 1), ("[",), ("F", 1), ("[",), ("B",), ("F", 1), ("]",), ("]",), ("%",), ("X", 1, 2)])
    sk = interpret(w)
    np.testing.assert_array_equal(sk.point_order, [0, 0, 1, 2])


def test_f_moves_and_connects_zero_length_skipped():
    sk = interpret(word([("F", 1), ("f", 2), ("F", 0), ("F", 1)]))
    np.testing.assert_allclose(sk.point_position[:, 2], [0, 1, 3, 4])
    np.testing.assert_allclose(sk.segment_length[1:], [1, 2, 1])


def test_bracket_errors():
    with pytest.raises(ValueError, match=r"word\[1\].*without"):
        interpret(word([("F",), ("]",)]))
    with pytest.raises(ValueError, match="never closed"):
        interpret(word([("[",), ("F",)]))
    with pytest.raises(TypeError, match="TurtleSettings"):
        interpret(word([("F",)]), {"step": 1})
    with pytest.raises(ValueError, match="width"):
        interpret(word([("!", -1), ("F",)]))


# -- widths --------------------------------------------------------------------------------------


def test_explicit_widths_are_diameters_and_only_taper():
    w = word([("!", 0.4), ("F", 1), ("[",), ("!", 0.9), ("F", 1), ("]",), ("!", 0.2), ("F", 1)])
    sk = interpret(w)
    # root takes the widest segment leaving it; the lateral asks for 0.45 but is clamped to its parent
    np.testing.assert_allclose(sk.point_radius, [0.2, 0.2, 0.2, 0.1])


def test_pipe_model():
    # trunk point 1 carries two tips; exponent 2 -> r1 = sqrt(2) * tip; root = r1
    w = word([("F", 1), ("[",), ("+",), ("F", 1), ("]",), ("F", 1)])
    sk = interpret(w, TurtleSettings(width_mode="pipe", tip_radius=0.01, pipe_exponent=2.0))
    np.testing.assert_allclose(sk.point_radius, [0.01 * math.sqrt(2)] * 2 + [0.01, 0.01])
    sk3 = interpret(w, TurtleSettings(width_mode="pipe", tip_radius=0.01, pipe_exponent=3.0))
    np.testing.assert_allclose(sk3.point_radius[1], 0.01 * 2 ** (1 / 3))
    # children never thicker than their parent
    r = sk.point_radius
    assert np.all(r[1:] <= r[sk.point_parent[1:]] + 1e-15)


# -- leaves --------------------------------------------------------------------------------------


def test_polygon_leaf_area_normal_and_attachment():
    # a unit square in the turtle's H-L plane, drawn from point 1; the polygon adds no points
    w = word([("F", 1), ("[",), ("{",), (".",), ("F", 1), (".",), ("+", 90), ("F", 1), (".",), ("+", 90),
              ("F", 1), (".",), ("}",), ("]",), ("F", 1)])
    sk = interpret(w)
    assert sk.point_count == 3 and sk.leaf_count == 1
    assert sk.leaf_point[0] == 1
    np.testing.assert_allclose(sk.leaf_area, [1.0])
    np.testing.assert_allclose(np.abs(sk.leaf_normal[0]), (0, 1, 0), atol=1e-12)  # normal along +-U
    np.testing.assert_allclose(sk.leaf_position[0], (-0.5, 0, 1.5), atol=1e-12)
    # the polygon added no points; after ] the last F continues from (0,0,1)
    np.testing.assert_allclose(sk.point_position[2], (0, 0, 2), atol=1e-12)


def test_polygon_without_dots_uses_moves():
    w = word([("[",), ("{",), ("F", 1), ("+", 90), ("F", 2), ("}",), ("]",), ("F", 1)])
    sk = interpret(w)
    np.testing.assert_allclose(sk.leaf_area, [1.0])  # right triangle with legs 1 and 2
    np.testing.assert_array_equal(sk.leaf_point, [0])


def test_tilde_leaf():
    sk = interpret(word([("F", 1), ("~", 0.2), ("~",)]), TurtleSettings(leaf_size=0.1))
    np.testing.assert_allclose(sk.leaf_area, LEAF_ELLIPSE_AREA_FACTOR * np.array([0.04, 0.01]))
    np.testing.assert_allclose(sk.leaf_position[0], (0, 0, 1.1))
    np.testing.assert_allclose(sk.leaf_normal, [(0, -1, 0)] * 2, atol=1e-12)
    np.testing.assert_array_equal(sk.leaf_point, [1, 1])


# -- tropism -------------------------------------------------------------------------------------


def branch_tip(pieces, elasticity, length=2.0, tropism=(0, 0, -1)):
    settings = TurtleSettings(heading=(1, 0, 0), left=(0, 1, 0), elasticity=elasticity, tropism=tropism)
    w = [Module("F", (length / pieces,))] * pieces
    return interpret(w, settings).point_position[-1]


def test_tropism_bends_toward_t():
    p = branch_tip(20, 0.5)
    assert p[2] < -0.3  # drooped
    assert abs(p[1]) < 1e-12  # in the plane of H and T
    np.testing.assert_allclose(branch_tip(20, 0.0), (2, 0, 0), atol=1e-12)


def test_tropism_is_per_unit_length_not_per_segment():
    # Exact: the heading angle theta from T obeys dtheta/ds = -e sin(theta) (ABOP's e|H x T| per metre)
    e, L = 0.5, 2.0
    s = np.linspace(0, L, 20001)
    theta = 2 * np.arctan(np.tan(np.pi / 4) * np.exp(-e * s))  # from theta0 = pi/2
    # heading makes angle theta with -Z: H = (sin theta, 0, -cos theta)
    ref = np.array([np.trapezoid(np.sin(theta), s), 0.0, np.trapezoid(-np.cos(theta), s)])
    errors = [np.linalg.norm(branch_tip(n, e, L) - ref) for n in (2, 8, 32)]
    assert errors[2] < 2e-4
    assert errors[0] > errors[1] > errors[2]  # converges with refinement
    assert errors[1] / errors[2] > 10  # second order: 4x finer -> about 16x smaller
    # and the coarse and fine branches are nearly the same
    assert np.linalg.norm(branch_tip(8, e, L) - branch_tip(64, e, L)) < 0.01


def test_tropism_never_bends_past_t():
    sk = interpret([Module("F", (0.5,))] * 200, TurtleSettings(heading=(1, 0, 0), left=(0, 1, 0),
                                                               elasticity=50.0, tropism=(0, 0, -1)))
    d = np.diff(sk.point_position, axis=0)
    d /= np.linalg.norm(d, axis=1)[:, None]
    np.testing.assert_allclose(d[-1], (0, 0, -1), atol=1e-12)
    assert np.all(d[:, 0] >= -1e-12)  # never swings back past the vertical


def test_tropism_heading_is_exactly_independent_of_cutting():
    def heading(pieces):
        settings = TurtleSettings(heading=(1, 0, 0), left=(0, 1, 0), elasticity=0.7, tropism=(0, 0, -1))
        w = [Module("F", (1.5 / pieces,))] * pieces + [Module("F", (1e-9,))]
        p = interpret(w, settings).point_position
        return (p[-1] - p[-2]) / np.linalg.norm(p[-1] - p[-2])

    np.testing.assert_allclose(heading(1), heading(37), atol=1e-7)


# -- Honda's monopodial tree (ABOP Fig. 2.6a), from the preset ------------------------------------


def test_honda_2_6a_acceptance():
    presets = pytest.importorskip("growth.presets")
    from growth.lsystem import derive

    ls = presets.load_preset("honda_2_6a")
    w = derive(ls, steps=10)
    sk = interpret(w, ls.turtle)
    assert sk.point_count - 1 == 1023  # segments
    trunk = np.flatnonzero(sk.point_branch == 0)
    assert trunk.size == 11  # root + 10 trunk segments
    # straight trunk along +Z, tip at sum 0.9^k, k < 10
    np.testing.assert_allclose(sk.point_position[trunk][:, :2], 0.0, atol=1e-12)
    expected_height = sum(0.9**k for k in range(10))
    assert abs(expected_height - 6.5132) < 1e-4
    np.testing.assert_allclose(sk.point_position[trunk[-1], 2], expected_height, rtol=1e-12)
    # every apex module carries width w0 * 0.707^10 (w0 = 0.25 m: the book's 10 resized to metres);
    # the last drawn segment of every branch is one step older, so every tip point has radius
    # (w0 * 0.707^9) / 2 (radius = width / 2)
    apex = [m for m in w if m.symbol in "ABC"]
    np.testing.assert_allclose([m.params[1] for m in apex], ls.constants["w0"] * 0.707**10, rtol=1e-12)
    tips = np.flatnonzero(sk.point_child_count == 0)
    assert tips.size == 512
    np.testing.assert_allclose(sk.point_radius[tips], ls.constants["w0"] * 0.707**9 / 2, rtol=1e-12)
    np.testing.assert_allclose(sk.point_radius[0], ls.constants["w0"] / 2)


def test_leaf_frames_recorded_and_area_matches_the_card():
    """`~(s)` records its axis (the heading), length s and width s/2; area = fill * length * width."""
    from growth.leafshape import LeafShape, leaf_fill

    sk = interpret(word([("F", 1), ("~", 0.2), ("+", 90), ("~", 0.1)]))
    assert sk.leaf_shape is LeafShape.ELLIPSE
    np.testing.assert_allclose(sk.leaf_axis[0], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(np.abs(sk.leaf_axis @ sk.leaf_normal.T).diagonal(), 0.0, atol=1e-12)
    np.testing.assert_allclose(sk.leaf_length, [0.2, 0.1])
    np.testing.assert_allclose(sk.leaf_width, [0.1, 0.05])
    np.testing.assert_allclose(sk.leaf_area, leaf_fill("ellipse") * sk.leaf_length * sk.leaf_width)


def test_leaf_shapes_are_closed_outlines_in_the_unit_box():
    from growth.leafshape import LeafShape, leaf_fill, leaf_outline, leaf_width

    for shape in LeafShape:
        out = leaf_outline(shape)
        assert out[0].tolist() == [0.0, 0.0] and out[:, 0].max() == 1.0
        assert np.all(np.abs(out[:, 1]) <= 0.5 + 1e-12)
        assert 0.4 < leaf_fill(shape) < 1.0
        assert leaf_width(shape, 0.1, leaf_fill(shape) * 0.1 * 0.03) == pytest.approx(0.03)
    with pytest.raises(ValueError, match="unknown leaf shape 'palm'"):
        LeafShape.parse("palm")


def test_polygon_leaf_axis_runs_from_the_first_vertex_through_the_centroid():
    w = word([("{",), (".",), ("G", 1), ("+", 90), ("G", 0.5), (".",), ("+", 90), ("G", 1), (".",), ("}",)])
    sk = interpret(w)
    ax = sk.leaf_axis[0]
    assert abs(ax @ sk.leaf_normal[0]) < 1e-12 and np.linalg.norm(ax) == pytest.approx(1.0)
    assert sk.leaf_length[0] > 0 and sk.leaf_width[0] > 0


# --- the compiled turtle against the per-module Python turtle (the reference) -------------------

_FIELDS = ("point_position", "point_parent", "point_radius", "point_branch", "point_order", "point_color",
           "leaf_point", "leaf_position", "leaf_normal", "leaf_area", "leaf_axis", "leaf_length", "leaf_width")


def _both(word, settings):
    import growth.turtle as turtle_mod

    fast = turtle_mod._interpret_kernel(list(word), settings)
    assert fast is not None
    slow = turtle_mod._interpret_python(list(word), settings)
    for name in _FIELDS:
        a, b = getattr(fast, name), getattr(slow, name)
        assert a.shape == b.shape, name
        assert np.allclose(a, b, rtol=1e-12, atol=1e-12), name
    assert fast.leaf_shape == slow.leaf_shape
    return fast


def test_kernel_equals_python_turtle_on_presets():
    from growth.lsystem import derive
    from growth.presets import load_preset, preset_names

    compared = 0
    for name in preset_names():
        ls = load_preset(name)
        word = derive(ls, steps=min(ls.derivation_length, 6), rng=1)
        _both(word, ls.turtle)
        compared += 1
    assert compared >= 13  # every rule-file preset


def test_kernel_equals_python_turtle_on_random_words():
    import dataclasses

    from growth.skeleton import TropismMode
    from growth.word import Module

    rng = np.random.default_rng(3)
    symbols = ["F", "f", "+", "-", "&", "^", "\\", "/", "|", "$", "@v", "!", "'", "~", "@Ts", "A", "G", "."]
    for case in range(60):
        word, depth = [], 0
        for _ in range(300):
            r = rng.random()
            if r < 0.08:
                word.append(Module("["))
                depth += 1
                continue
            if r < 0.16 and depth:
                word.append(Module("]"))
                depth -= 1
                continue
            if r < 0.18:
                word.append(Module("@Tp", tuple(rng.normal(size=3))))
                continue
            sym = symbols[rng.integers(len(symbols))]
            params = ()
            if rng.random() < 0.5 or sym == "@Ts":
                params = (float(rng.uniform(0.01, 2.0)),) if sym not in "+-&^\\/" else (float(rng.uniform(-90, 90)),)
            if sym == "!" and params:
                params = (float(rng.uniform(0, 0.1)),)
            word.append(Module(sym, params))
        word += [Module("]")] * depth
        settings = TurtleSettings(
            elasticity=float(rng.uniform(0, 0.5)),
            tropism=tuple(rng.normal(size=3)),
            tropism_mode=TropismMode.PER_STEP if case % 2 else TropismMode.EXACT,
            width_mode="pipe" if case % 3 == 0 else "explicit",
            up_axis="y" if case % 5 == 0 else "z",
            width_increment=0.005 if case % 4 == 0 else None,
        )
        _both(word, settings)
        _both(word, dataclasses.replace(settings, elasticity=0.0))


def test_kernel_errors_match_the_python_turtle():
    import growth.turtle as turtle_mod
    from growth.turtle import TurtleError
    from growth.word import Module

    cases = [
        [Module("F")] * 70 + [Module("F", (math.inf,))],
        [Module("F")] * 70 + [Module("+", (math.nan,))],
        [Module("F")] * 70 + [Module("!", (-1.0,))],
        [Module("F")] * 70 + [Module("]")],
        [Module("F")] * 70 + [Module("[")],
        [Module("F")] * 70 + [Module("@Tp", (1.0, 2.0))],
        [Module("F")] * 70 + [Module("~", (0.0,))],
        [Module("F", (1e308,))] * 70,
    ]
    for word in cases:
        errors = []
        for use in (True, False):
            turtle_mod.USE_KERNEL = use
            try:
                with pytest.raises(TurtleError) as info:
                    interpret(word)
            finally:
                turtle_mod.USE_KERNEL = True
            errors.append((info.value.index, info.value.module, info.value.reason))
        assert errors[0] == errors[1]


def test_kernel_draws_polygons_as_the_python_turtle():
    """Polygons (``{ . F G }``, the species' leaf clusters) in the kernel: the same leaves, in the same order."""
    import growth.turtle as turtle_mod
    from growth.lsystem import parse_word
    from growth.species import expand, load_species, species_turtle

    word = parse_word("F" * 70 + "{.+(90)F.+(90)F.}F[{G+(30)G.+(20)G.-(50)G.}]~{F+(90)F+(90)F}[{.{G.+(90)G.+(90)G.}.F.}]"
                      "{G(0.5)~(0.2)G(0.5)}~{")
    fast = _both(word, TurtleSettings())
    slow = turtle_mod._interpret_python(word, TurtleSettings())
    assert fast.leaf_count == slow.leaf_count == 8  # 5 outlines with an area, 3 blades; nothing for '{' alone
    assert np.array_equal(fast.leaf_area, slow.leaf_area) and np.array_equal(fast.leaf_point, slow.leaf_point)
    sp = load_species("lombardy_poplar")  # the default bake's tree: 1 344 leaf clusters '{ G ~ }'
    exp = expand(sp.params, rng=sp.seed, levels=2)
    _both(exp.word, species_turtle(exp))
    with pytest.raises(turtle_mod.TurtleError, match="without a matching"):
        interpret(parse_word("F" * 70 + "}"))
