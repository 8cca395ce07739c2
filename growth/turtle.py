"""The 3D turtle: interprets an L-system word into a TreeSkeleton (fine polylines with radii).

Frame and sign conventions (pinned by ``tests/growth/test_turtle.py``)
----------------------------------------------------------------------
The turtle carries an orthonormal right-handed frame H (heading), L (left), U (up) with
``U = H x L`` (ABOP ch. 1.5). World Z is up. The default start is ``H = (0, 0, 1)`` (straight up)
and ``L = (-1, 0, 0)``, hence ``U = (0, -1, 0)``.

Every turn is a *right-handed* rotation by the given angle about one of the turtle's own axes:

=========  ====================================  =====================================
symbol     rotation                              effect (default frame, angle 90)
=========  ====================================  =====================================
``+(a)``   +a about U  (H turns toward L)        ``+(90)F`` ends at (-1, 0, 0)
``-(a)``   -a about U  (H turns away from L)     ``-(90)F`` ends at (+1, 0, 0)
``&(a)``   +a about L  (pitch down: H -> -U)     ``&(90)F`` ends at (0, +1, 0)
``^(a)``   -a about L  (pitch up:   H -> +U)     ``^(90)F`` ends at (0, -1, 0)
``\\(a)``  +a about H  (roll left:  L -> U)      ``\\(90)`` sends L to (0, -1, 0)
``/(a)``   -a about H  (roll right: L -> -U)     ``/(90)`` sends L to (0, +1, 0)
``|``      180 degrees about U (turn around)
``$``      roll about H so that L is horizontal: ``L = V x H / |V x H|``, V = +Z (ABOP p. 57)
=========  ====================================  =====================================

Angles written in the word are in **degrees** (the rule-text edge); a turn without a parameter uses
``settings.angle`` (radians).

Other symbols
-------------
- ``F(l)``: move forward by ``l`` metres (default ``settings.step``) drawing a segment: one new
  skeleton point. Consecutive ``F`` on one axis make a chain. ``F(0)`` adds nothing.
- ``f(l)``: move forward without drawing. A skeleton is one connected plant, so outside a polygon
  ``f`` still adds a point (the wood must connect); it *breaks nothing* and is therefore equivalent
  to ``F`` there. Inside ``{ }`` it only moves the turtle (leaf outlines).
- ``G(l)``: inside a polygon, move without recording a vertex; outside a polygon it is ignored.
- ``[`` / ``]``: push / pop the turtle state (position, frame, width, current point). The first
  ``F`` after a ``[`` starts a new *branch* (axis) with its own id and order ``parent order + 1``;
  ``[[F]F]`` makes two laterals from the same point.
- ``!(w)``: set the turtle width ``w`` (a diameter, metres, as in ABOP); the skeleton stores
  ``radius = w / 2``. ``!`` without a parameter decrements the width by
  ``settings.width_increment`` (cpfg; default a tenth of ``settings.width``), never below 0.
- ``'(n)``: set the colour index to ``n``; ``'`` without a parameter adds
  ``settings.color_increment`` (cpfg). Each point records the index its segment was drawn with
  (``TreeSkeleton.point_color``).
- ``@Ts(e)``: set the elasticity to ``e`` from here on along this branch (saved by ``[``);
  ``@Tp(x,y,z)``: set the tropism vector (in the ``settings.up_axis`` frame). ``@v`` is ``$``.
- ``{`` ... ``}``: a polygon (leaf blade). ``.`` records a vertex; if a polygon has fewer than three
  ``.`` vertices its outline is the start position plus every ``F``/``f`` move inside it. ``}``
  emits a leaf record (area by Newell's vector area, normal, centroid) hanging from the skeleton
  point the turtle stood on at ``{``. Nothing inside a polygon adds skeleton points.
- ``~(s)``: a leaf blade of length ``s`` metres (default ``settings.leaf_size``): an ellipse of
  length ``s`` and width ``s / 2`` (area ``pi s^2 / 8``) centred ``s / 2`` ahead along H, its
  normal U, hanging from the current point. The turtle does not move.
- ``%`` is ignored here (the cut is done at derivation); every other symbol is an L-system variable
  and ignored.

Tropism
-------
With ``settings.elasticity`` e [rad/m] > 0, a drawn step bends the frame toward the tropism vector
T about the axis H x T at the rate ``e * |H x T|`` per metre (ABOP's ``alpha = e |H x T|`` read per
unit length; T unnormalised scales e by |T|). Along one step the angle theta between H and T obeys
``dtheta/ds = -e |T| sin(theta)``, which the turtle integrates exactly (``tan(theta/2)`` decays as
``exp(-e |T| s)``), so the heading after an ``F(l)`` does not depend on how it is cut into pieces
and never passes T. The segment itself is drawn along the heading at its middle (half the bend
before, half after), so positions converge as 1/n^2 when an ``F`` is cut into n pieces (pinned by a
test). ABOP's discrete rule (bend by ``e |H x T|`` after each F) is the first-order version of this; it
is used instead when ``settings.tropism_mode`` is ``"per step"`` (e is then radians per step: after
each ``F``/``f`` segment, H turns toward T by ``e |H x T|`` about ``H x T``).

Widths
------
``width_mode="explicit"``: each point's radius is half the turtle width when its segment was
drawn; radii may only taper, so each point is clamped to at most its parent point's radius (a
child is never thicker than its parent at the attachment point). ``width_mode="pipe"``: tips get
``settings.tip_radius`` and every other point ``r = (sum of r_child^a)^(1/a)``, a =
``settings.pipe_exponent`` (Leonardo's rule for a = 2). The root point takes the same rule.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from growth.leafshape import LeafShape, leaf_fill
from growth.skeleton import TreeSkeleton, TropismMode, TurtleSettings, WidthMode

__all__ = ["interpret", "interpret_rules", "TurtleError", "LEAF_ELLIPSE_AREA_FACTOR", "TURTLE_SYMBOLS"]

#: every symbol the turtle gives a meaning to (docs/rules.md documents each; a test checks it).
TURTLE_SYMBOLS = ("F", "f", "G", "+", "-", "&", "^", "\\", "/", "|", "$", "@v", "[", "]", "!", "'", "{", "}",
                  ".", "~", "@Ts", "@Tp", "%")

#: area of a ``~(s)`` blade is this times ``s^2`` (an ellipse s long and s/2 wide: pi/4 * s * s/2).
LEAF_ELLIPSE_AREA_FACTOR = 0.5 * leaf_fill(LeafShape.ELLIPSE)
"""Area of a ``~(s)`` blade over s^2: the ellipse outline of length s and width s / 2."""

_TURN = {"+": 0, "-": 1, "&": 2, "^": 3, "\\": 4, "/": 5}


class TurtleError(ValueError):
    """A module of the word the turtle cannot draw (a non-finite length or angle, a bad width).

    Attributes:
        index: position of the module in the word.
        module: the module, in rule notation (e.g. ``"F(inf)"``).
        reason: what is wrong with it.
    """

    def __init__(self, index: int, module: str, reason: str) -> None:
        self.index = index
        self.module = module
        self.reason = reason
        super().__init__(f"word[{index}] {module}: {reason}")


def _module_text(module) -> str:
    sym, p = module
    if not p:
        return str(sym)
    return f"{sym}(" + ",".join(f"{float(v):g}" for v in p) + ")"


def _world(v, up_axis: str):
    """A vector written in the ``up_axis`` frame, in the Z-up world."""
    x, y, z = (float(c) for c in v)
    return (x, -z, y) if up_axis == "y" else (x, y, z)


def _unit(v, name: str) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in v)
    n = math.sqrt(x * x + y * y + z * z)
    if not (n > 0 and math.isfinite(n)):
        raise ValueError(f"TurtleSettings.{name} must be a finite non-zero 3-vector, got {tuple(v)!r}")
    return x / n, y / n, z / n


def _start_frame(settings: TurtleSettings):
    hx, hy, hz = _unit(settings.heading, "heading")
    lx, ly, lz = _unit(settings.left, "left")
    d = hx * lx + hy * ly + hz * lz
    lx, ly, lz = lx - d * hx, ly - d * hy, lz - d * hz
    n = math.sqrt(lx * lx + ly * ly + lz * lz)
    if n < 1e-9:
        raise ValueError(
            f"TurtleSettings.left {tuple(settings.left)!r} is parallel to heading {tuple(settings.heading)!r}"
        )
    lx, ly, lz = lx / n, ly / n, lz / n
    return hx, hy, hz, lx, ly, lz


def _polygon_leaf(vertices: list[tuple[float, float, float]]):
    """Newell vector area of a closed outline: (area, normal, centroid) or None if degenerate."""
    clean = [vertices[0]]
    for v in vertices[1:]:
        if v != clean[-1]:
            clean.append(v)
    if len(clean) > 1 and clean[-1] == clean[0]:
        clean.pop()
    if len(clean) < 3:
        return None
    a = np.asarray(clean)
    b = np.roll(a, -1, axis=0)
    vec = 0.5 * np.cross(a, b).sum(axis=0)
    area = float(np.linalg.norm(vec))
    if not area > 0:
        return None
    normal = vec / area
    centre = a.mean(axis=0)
    # blade axis: from the first vertex (the petiole) through the centroid, in the blade's plane
    d = centre - a[0]
    d -= normal * float(d @ normal)
    dn = float(np.linalg.norm(d))
    if dn < 1e-12:
        return area, normal, centre, None, None
    axis = d / dn
    along = (a - a[0]) @ axis
    length = float(along.max() - min(0.0, float(along.min())))
    return area, normal, centre, axis, length


def interpret(word: Iterable, settings: TurtleSettings | None = None) -> TreeSkeleton:
    """Interpret a word with the 3D turtle into a TreeSkeleton.

    Args:
        word: sequence of ``growth.word.Module`` (or any ``(symbol, params)`` pairs). Lengths and
            widths in metres, angles in degrees.
        settings: turtle settings (default ``TurtleSettings()``).

    Returns:
        The skeleton: point 0 is the root at the origin, one point per drawn step, parents first,
        with radii, branch ids and orders, and one leaf record per polygon or ``~`` module.

    Raises:
        TypeError: ``settings`` is not a TurtleSettings, or a module is not a (symbol, params) pair.
        TurtleError: (a ``ValueError``) a module the turtle cannot draw: a non-finite length or
            angle, a negative width, a bracket ``]`` without its ``[``; it names the word position.
    """
    if settings is None:
        settings = TurtleSettings()
    if not isinstance(settings, TurtleSettings):
        raise TypeError(f"settings must be a TurtleSettings, got {type(settings).__name__}")
    if not isinstance(word, list):
        word = list(word)
    if USE_KERNEL and len(word) >= KERNEL_MIN_MODULES:
        skeleton = _interpret_kernel(word, settings)
        if skeleton is not None:
            return skeleton
    return _interpret_python(word, settings)


#: interpret words with the compiled turtle (growth.turtle_kernel); tests switch it off to compare.
USE_KERNEL = True
#: shorter words go through the Python turtle (no compile or array set-up for a handful of modules)
KERNEL_MIN_MODULES = 64


def _interpret_kernel(word: list, settings: TurtleSettings) -> TreeSkeleton | None:
    """The compiled turtle, or None where it does not apply (odd modules, no numba)."""
    try:
        from growth import turtle_kernel
    except ImportError:  # pragma: no cover - numba is a base dependency
        return None
    frame = _start_frame(settings)
    try:
        points, leaves = turtle_kernel.run(word, settings, frame)
    except (TypeError, ValueError, IndexError):
        return None  # not (symbol, params) pairs of numbers: the Python turtle names the module
    if points is None:
        code, index = leaves
        if code == -1:
            raise TurtleError(index, "[", f"{index} '[' never closed by ']'")
        text = "]" if code == 4 else "}" if code == 9 else _module_text(word[index])
        raise TurtleError(index, text, turtle_kernel.REASONS[code])
    pos = points["position"]
    _check_finite(pos[:, 0], pos[:, 1], pos[:, 2], points["word"], word)
    radius = points["radius"]
    if not np.isfinite(radius).all():
        raise TurtleError(-1, "", f"the pipe model gives radii beyond the largest float (tip radius "
                                  f"{settings.tip_radius:g} m, exponent {settings.pipe_exponent:g})")
    length = leaves["length"]
    area = leaves["area"] if "area" in leaves else 0.5 * leaf_fill(settings.leaf_shape) * length * length
    return TreeSkeleton(
        point_position=pos,
        point_parent=points["parent"],
        point_radius=radius,
        point_branch=points["branch"],
        point_order=points["order"],
        leaf_point=leaves["point"],
        leaf_position=leaves["position"],
        leaf_normal=leaves["normal"],
        leaf_area=area,
        leaf_axis=leaves["axis"],
        leaf_length=length,
        leaf_width=_leaf_widths(area, length, settings.leaf_shape),
        leaf_shape=settings.leaf_shape,
        point_color=points["color"],
    )


def interpret_rules(
    lsystem,
    *,
    steps: int | None = None,
    rng=None,
    progress=None,
    max_modules: int | None = None,
):
    """Derive ``lsystem``, apply its homomorphism and interpret the word: ``(word, skeleton)``.

    The one call from rules to a skeleton. A module the turtle cannot draw is reported as a
    ``RuleError`` naming the rule (file, line and column of the successor module) that wrote it,
    e.g. ``tree.rules:4:12: module F(inf) written by the production here cannot be drawn: ...``.

    Args:
        lsystem: a ``growth.lsystem.LSystem``.
        steps, rng, progress, max_modules: as ``growth.lsystem.derive``.
    """
    from growth.lsystem import DEFAULT_MAX_MODULES, RuleError, apply_homomorphism, derive, module_origin

    limit = DEFAULT_MAX_MODULES if max_modules is None else max_modules
    word = derive(lsystem, steps=steps, rng=rng, progress=progress, max_modules=limit)
    word = apply_homomorphism(lsystem, word, rng=rng, max_modules=limit)
    try:
        skeleton = interpret(word, lsystem.turtle)
    except TurtleError as exc:
        what, line, column = module_origin(lsystem, exc.index, steps=steps, rng=rng)
        by = "the axiom" if what == "axiom" else f"the {what} rule here"
        raise RuleError(
            f"module {exc.module} (word position {exc.index}) written by {by} cannot be drawn: {exc.reason}",
            source=lsystem.source,
            line=line,
            column=column,
        ) from None
    return word, skeleton


def _bend(alpha, ax, ay, az, hx, hy, hz, lx, ly, lz):
    """Rotate H and L by ``alpha`` about the unit axis a (Rodrigues), re-orthonormalised; returns H, L, U."""
    c = math.cos(alpha)
    s = math.sin(alpha)
    k = 1.0 - c
    d = ax * hx + ay * hy + az * hz
    hx, hy, hz = (
        hx * c + (ay * hz - az * hy) * s + ax * d * k,
        hy * c + (az * hx - ax * hz) * s + ay * d * k,
        hz * c + (ax * hy - ay * hx) * s + az * d * k,
    )
    d = ax * lx + ay * ly + az * lz
    lx, ly, lz = (
        lx * c + (ay * lz - az * ly) * s + ax * d * k,
        ly * c + (az * lx - ax * lz) * s + ay * d * k,
        lz * c + (ax * ly - ay * lx) * s + az * d * k,
    )
    # re-orthonormalise (rounding drift over long words)
    n = math.sqrt(hx * hx + hy * hy + hz * hz)
    hx, hy, hz = hx / n, hy / n, hz / n
    d = lx * hx + ly * hy + lz * hz
    lx, ly, lz = lx - d * hx, ly - d * hy, lz - d * hz
    n = math.sqrt(lx * lx + ly * ly + lz * lz)
    lx, ly, lz = lx / n, ly / n, lz / n
    return hx, hy, hz, lx, ly, lz, hy * lz - hz * ly, hz * lx - hx * lz, hx * ly - hy * lx


def _interpret_python(word: Iterable, settings: TurtleSettings) -> TreeSkeleton:
    """The per-module turtle (the reference the compiled kernel is tested against)."""
    hx, hy, hz, lx, ly, lz = _start_frame(settings)
    ux, uy, uz = hy * lz - hz * ly, hz * lx - hx * lz, hx * ly - hy * lx
    x = y = z = 0.0
    step = float(settings.step)
    default_angle = float(settings.angle)
    ca0, sa0 = math.cos(default_angle), math.sin(default_angle)
    deg = math.pi / 180.0
    width = float(settings.width)
    width_inc = 0.1 * width if settings.width_increment is None else float(settings.width_increment)
    color = 0.0
    color_inc = float(settings.color_increment)
    leaf_size = float(settings.leaf_size)
    leaf_shape = settings.leaf_shape
    up_axis = settings.up_axis
    per_step = settings.tropism_mode == TropismMode.PER_STEP
    e = float(settings.elasticity)
    tx, ty, tz = (float(c) for c in settings.tropism)

    def tropism_state(e, tx, ty, tz):
        t_norm = math.sqrt(tx * tx + ty * ty + tz * tz)
        if e > 0 and t_norm > 0:
            # ABOP: |H x T| with T unnormalised scales the bend
            return True, tx / t_norm, ty / t_norm, tz / t_norm, e * t_norm
        return False, tx, ty, tz, 0.0

    bend, tx, ty, tz, e_eff = tropism_state(e, tx, ty, tz)

    # point arrays as plain lists (fast appends), root first
    px = [0.0]
    py = [0.0]
    pz = [0.0]
    parent = [-1]
    pwidth = [width]
    pcolor = [color]
    pbranch = [0]
    porder = [0]
    pword = [-1]  # word index of the module that drew each point (for error messages)
    cur = 0
    branch = 0
    order = 0
    next_branch = 1
    pending = False
    stack = []
    # leaves
    leaf_point: list[int] = []
    leaf_pos: list = []
    leaf_nrm: list = []
    leaf_area: list[float] = []
    leaf_ax: list = []
    leaf_len: list[float] = []
    leaf_area_factor = 0.5 * leaf_fill(leaf_shape)
    # polygons: stack of [attach_point, dot_vertices, move_vertices]
    polys: list = []

    turn = _TURN
    sqrt = math.sqrt
    cos = math.cos
    sin = math.sin
    atan2 = math.atan2
    atan = math.atan
    tan = math.tan
    exp = math.exp
    inf = math.inf

    for index, module in enumerate(word):
        try:
            sym, p = module
        except (TypeError, ValueError):
            raise TypeError(f"word[{index}] is not a (symbol, params) module: {module!r}") from None
        if sym == "F" or sym == "f":
            ln = float(p[0]) if p else step
            if not -inf < ln < inf:
                raise TurtleError(index, _module_text(module), "the length must be a finite number of metres")
            if polys:
                x += hx * ln
                y += hy * ln
                z += hz * ln
                polys[-1][2].append((x, y, z))
                continue
            if ln == 0.0:
                continue
            if bend and per_step:
                # ABOP: draw along H, then turn H toward T by e |H x T| about H x T
                x += hx * ln
                y += hy * ln
                z += hz * ln
                cx = hy * tz - hz * ty
                cy = hz * tx - hx * tz
                cz = hx * ty - hy * tx
                sn = sqrt(cx * cx + cy * cy + cz * cz)
                if sn > 1e-12:
                    hx, hy, hz, lx, ly, lz, ux, uy, uz = _bend(
                        e_eff * sn, cx / sn, cy / sn, cz / sn, hx, hy, hz, lx, ly, lz
                    )
            elif bend:
                # first half of the bend (midpoint rule)
                for _half in (0, 1):
                    cx = hy * tz - hz * ty
                    cy = hz * tx - hx * tz
                    cz = hx * ty - hy * tx
                    sn = sqrt(cx * cx + cy * cy + cz * cz)
                    if sn > 1e-12:
                        # exact bend over half the step: the angle theta between H and T obeys
                        # dtheta/ds = -e sin(theta), so tan(theta/2) decays as exp(-e s)
                        theta = atan2(sn, hx * tx + hy * ty + hz * tz)
                        alpha = theta - 2.0 * atan(tan(0.5 * theta) * exp(-0.5 * e_eff * abs(ln)))
                        hx, hy, hz, lx, ly, lz, ux, uy, uz = _bend(
                            alpha, cx / sn, cy / sn, cz / sn, hx, hy, hz, lx, ly, lz
                        )
                    if _half == 0:
                        x += hx * ln
                        y += hy * ln
                        z += hz * ln
            else:
                x += hx * ln
                y += hy * ln
                z += hz * ln
            if pending:
                branch = next_branch
                next_branch += 1
                order += 1
                pending = False
            px.append(x)
            py.append(y)
            pz.append(z)
            parent.append(cur)
            pwidth.append(width)
            pcolor.append(color)
            pbranch.append(branch)
            porder.append(order)
            pword.append(index)
            cur = len(px) - 1
            continue
        code = turn.get(sym)
        if code is not None:
            if p:
                a = float(p[0]) * deg
                if not -inf < a < inf:
                    raise TurtleError(index, _module_text(module), "the angle must be a finite number of degrees")
                c = cos(a)
                s = sin(a)
            else:
                c = ca0
                s = sa0
            if code == 0:  # + : +a about U, H toward L
                hx, hy, hz, lx, ly, lz = (
                    hx * c + lx * s, hy * c + ly * s, hz * c + lz * s,
                    lx * c - hx * s, ly * c - hy * s, lz * c - hz * s,
                )
            elif code == 1:  # - : -a about U
                hx, hy, hz, lx, ly, lz = (
                    hx * c - lx * s, hy * c - ly * s, hz * c - lz * s,
                    lx * c + hx * s, ly * c + hy * s, lz * c + hz * s,
                )
            elif code == 2:  # & : +a about L, H toward -U
                hx, hy, hz, ux, uy, uz = (
                    hx * c - ux * s, hy * c - uy * s, hz * c - uz * s,
                    ux * c + hx * s, uy * c + hy * s, uz * c + hz * s,
                )
            elif code == 3:  # ^ : -a about L
                hx, hy, hz, ux, uy, uz = (
                    hx * c + ux * s, hy * c + uy * s, hz * c + uz * s,
                    ux * c - hx * s, uy * c - hy * s, uz * c - hz * s,
                )
            elif code == 4:  # \ : +a about H, L toward U
                lx, ly, lz, ux, uy, uz = (
                    lx * c + ux * s, ly * c + uy * s, lz * c + uz * s,
                    ux * c - lx * s, uy * c - ly * s, uz * c - lz * s,
                )
            else:  # / : -a about H
                lx, ly, lz, ux, uy, uz = (
                    lx * c - ux * s, ly * c - uy * s, lz * c - uz * s,
                    ux * c + lx * s, uy * c + ly * s, uz * c + lz * s,
                )
            continue
        if sym == "[":
            stack.append((x, y, z, hx, hy, hz, lx, ly, lz, ux, uy, uz, width, color, cur, branch, order, pending,
                          bend, tx, ty, tz, e_eff, e))
            pending = True
        elif sym == "]":
            if not stack:
                raise TurtleError(index, "]", "']' without a matching '['")
            (x, y, z, hx, hy, hz, lx, ly, lz, ux, uy, uz, width, color, cur, branch, order, pending,
             bend, tx, ty, tz, e_eff, e) = stack.pop()
        elif sym == "!":
            if p:
                width = float(p[0])
                if not (width >= 0 and width < inf):
                    raise TurtleError(index, _module_text(module), "the width must be a finite diameter >= 0 m")
            else:
                width = max(0.0, width - width_inc)
        elif sym == "'":
            if p:
                color = float(p[0])
                if not -inf < color < inf:
                    raise TurtleError(index, _module_text(module), "the colour index must be finite")
            else:
                color += color_inc
        elif sym == "|":
            hx, hy, hz, lx, ly, lz = -hx, -hy, -hz, -lx, -ly, -lz
        elif sym == "$" or sym == "@v":
            # L = V x H / |V x H| with V = +Z
            cx, cy = -hy, hx
            n = sqrt(cx * cx + cy * cy)
            if n > 1e-12:
                lx, ly, lz = cx / n, cy / n, 0.0
                ux, uy, uz = hy * lz - hz * ly, hz * lx - hx * lz, hx * ly - hy * lx
        elif sym == "@Ts":
            if len(p) != 1 or not (float(p[0]) >= 0 and float(p[0]) < inf):
                raise TurtleError(index, _module_text(module), "@Ts(e) needs one elasticity e >= 0")
            e = float(p[0])
            bend, tx, ty, tz, e_eff = tropism_state(e, tx, ty, tz)
        elif sym == "@Tp":
            if len(p) != 3 or not all(-inf < float(v) < inf for v in p):
                raise TurtleError(index, _module_text(module), "@Tp(x,y,z) needs three finite numbers")
            # keep |T| (it scales the bend): un-normalise the current state's vector
            tx, ty, tz = _world(p, up_axis)
            bend, tx, ty, tz, e_eff = tropism_state(e, tx, ty, tz)
        elif sym == "{":
            polys.append([cur, [], [(x, y, z)]])
        elif sym == "}":
            if not polys:
                raise TurtleError(index, "}", "'}' without a matching '{'")
            attach, dots, moves = polys.pop()
            leaf = _polygon_leaf(dots if len(dots) >= 3 else moves)
            if leaf is not None:
                leaf_point.append(attach)
                leaf_area.append(leaf[0])
                leaf_nrm.append(leaf[1])
                leaf_pos.append(leaf[2])
                if leaf[3] is None:  # no petiole direction: any in-plane axis, ellipse proportions
                    nx, ny, nz = leaf[1]
                    ref = (0.0, 0.0, 1.0) if abs(nz) < 0.9 else (1.0, 0.0, 0.0)
                    ax = np.cross(leaf[1], np.cross(ref, leaf[1]))
                    leaf_ax.append(ax / np.linalg.norm(ax))
                    leaf_len.append(math.sqrt(2.0 * leaf[0] / leaf_fill(leaf_shape)))
                else:
                    leaf_ax.append(leaf[3])
                    leaf_len.append(leaf[4])
        elif sym == ".":
            if polys:
                polys[-1][1].append((x, y, z))
        elif sym == "G":
            if polys:
                ln = float(p[0]) if p else step
                if not -inf < ln < inf:
                    raise TurtleError(index, _module_text(module), "the length must be a finite number of metres")
                x += hx * ln
                y += hy * ln
                z += hz * ln
        elif sym == "~":
            s_len = float(p[0]) if p else leaf_size
            if not (0 < s_len <= 1e6):
                raise TurtleError(index, _module_text(module), "a leaf must be longer than 0 and at most 1e6 m")
            half = 0.5 * s_len
            leaf_point.append(cur)
            leaf_area.append(leaf_area_factor * s_len * s_len)
            leaf_nrm.append((ux, uy, uz))
            leaf_pos.append((x + hx * half, y + hy * half, z + hz * half))
            leaf_ax.append((hx, hy, hz))
            leaf_len.append(s_len)
        # anything else: an L-system variable, or '%': nothing to draw

    if stack:
        raise TurtleError(len(stack), "[", f"{len(stack)} '[' never closed by ']'")
    word_list = word if isinstance(word, (list, tuple)) else None
    _check_finite(px, py, pz, pword, word_list)
    return _skeleton(px, py, pz, parent, pwidth, pcolor, pbranch, porder, leaf_point, leaf_pos, leaf_nrm,
                     leaf_area, leaf_ax, leaf_len, settings)


def _check_finite(px, py, pz, pword, word) -> None:
    """Raise TurtleError at the first module whose point overflowed (sums of huge lengths)."""
    with np.errstate(over="ignore", invalid="ignore"):
        if math.isfinite(float(np.sum(px)) + float(np.sum(py)) + float(np.sum(pz))):
            return  # (a finite sum means every point is finite)
    bad = ~(np.isfinite(px) & np.isfinite(py) & np.isfinite(pz))
    k = int(np.argmax(bad))
    index = int(pword[k])
    text = _module_text(word[index]) if word is not None and 0 <= index < len(word) else "F"
    raise TurtleError(index, text, "the point it draws lies beyond the largest float (lengths too large)")


def _skeleton(px, py, pz, parent, pwidth, pcolor, pbranch, porder, leaf_point, leaf_pos, leaf_nrm, leaf_area,
              leaf_ax, leaf_len, settings: TurtleSettings) -> TreeSkeleton:
    n = len(px)
    position = np.column_stack((px, py, pz)) if n else np.zeros((0, 3))
    parent_arr = np.asarray(parent, dtype=np.int64)
    radius = _radii(parent_arr, 0.5 * np.asarray(pwidth, dtype=float), settings)
    if not np.isfinite(radius).all():
        raise TurtleError(-1, "", f"the pipe model gives radii beyond the largest float (tip radius "
                                  f"{settings.tip_radius:g} m, exponent {settings.pipe_exponent:g}, {n} points)")
    return TreeSkeleton(
        point_position=position,
        point_parent=parent_arr,
        point_radius=radius,
        point_branch=np.asarray(pbranch, dtype=np.int64),
        point_order=np.asarray(porder, dtype=np.int64),
        leaf_point=np.asarray(leaf_point, dtype=np.int64),
        leaf_position=np.asarray(leaf_pos, dtype=float).reshape(-1, 3),
        leaf_normal=np.asarray(leaf_nrm, dtype=float).reshape(-1, 3),
        leaf_area=np.asarray(leaf_area, dtype=float),
        leaf_axis=np.asarray(leaf_ax, dtype=float).reshape(-1, 3),
        leaf_length=np.asarray(leaf_len, dtype=float),
        leaf_width=_leaf_widths(leaf_area, leaf_len, settings.leaf_shape),
        leaf_shape=settings.leaf_shape,
        point_color=np.asarray(pcolor, dtype=float),
    )


def _leaf_widths(area, length, shape=LeafShape.ELLIPSE) -> np.ndarray:
    """Blade widths [m] that give cards of ``shape`` and these lengths their recorded areas."""
    ln = np.maximum(np.asarray(length, dtype=float), 1e-300)
    return np.asarray(area, dtype=float) / (leaf_fill(shape) * ln)


def _radii(parent: np.ndarray, drawn_radius: np.ndarray, settings: TurtleSettings) -> np.ndarray:
    """Point radii [m] from the drawn widths (explicit) or the pipe model, shape (point_count,)."""
    n = parent.shape[0]
    par = parent.tolist()
    if settings.width_mode == WidthMode.PIPE:
        a = float(settings.pipe_exponent)
        acc = [0.0] * n  # sum of r_child^a
        tip = float(settings.tip_radius) ** a
        for i in range(n - 1, 0, -1):
            v = acc[i] if acc[i] > 0.0 else tip
            acc[i] = v
            acc[par[i]] += v
        if acc[0] == 0.0:
            acc[0] = tip
        return np.asarray(acc) ** (1.0 / a)
    r = drawn_radius.tolist()
    if n > 1:
        # the root takes the widest segment that leaves it
        r[0] = max(r[i] for i in range(1, n) if par[i] == 0) if 0 in par[1:] else r[0]
    for i in range(1, n):
        rp = r[par[i]]
        if r[i] > rp:
            r[i] = rp
    return np.asarray(r, dtype=float)
