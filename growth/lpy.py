"""Read L-Py (``.lpy``) files: the declarative subset, into the same LSystem, without running Python.

L-Py files are Python with L-system sections. treesway reads only what can be read as data, with
its own tokenizer and expression parser (never ``eval``, ``exec`` or ``compile``); anything else is
a ``RuleError`` naming the construct and its line:column. The subset (docs/rules.md lists it):

- module-level constants ``NAME = expression`` (arithmetic over numbers and earlier constants);
- ``module A(x, y), B`` declarations; ``Axiom:``; ``derivation length:``; ``maximum depth:``;
  ``consider:`` / ``ignore:``;
- sections ``production:``, ``decomposition:``, ``interpretation:`` / ``homomorphism:``,
  ``endlsystem``; ``group N:`` / ``endgroup`` (only group 0 is active, as in L-Py when no Python
  code switches groups);
- rules ``lc < pred(x) > rc --> successor`` (``-->`` or ``->``), and rule blocks::

      A(x) :
          if x > 1:
              produce B(x - 1)
          elif x > 0:
              nproduce F(x)
              produce A(x - 1)
          else:
              produce

  (``if``/``elif``/``else`` with arithmetic conditions, ``nproduce`` and ``produce``);
- parameter expressions and conditions: numbers, names, ``+ - * / **``, comparisons, ``and or
  not``, ``True``/``False``, ``pi`` and the math functions ``sqrt exp log abs floor ceil min max
  pow sin cos tan asin acos atan atan2 degrees radians`` (trigonometry in radians, as in Python);
- L-Py's turtle modules mapped to treesway's (``_(w)`` and ``SetWidth(w)`` -> ``!(w)``,
  ``~l(s)`` -> ``~(s)``, ``;`` -> ``'``, ``@Ts``/``Elasticity`` -> ``@Ts``, ``@Tp``, ``@v`` and
  ``RollToVert`` -> ``$``, ``TurnLeft`` ... ``RollRight`` -> ``+ - ^ & \\ /``, ``TurnAround`` ->
  ``|``); those without an equivalent (``@O`` spheres, ``@c`` circles, generalized cylinders,
  ``@M`` move-to, ...) are refused by name.

Turtle defaults follow L-Py's: 60 degree turns, unit steps, width 0.1.
"""

from __future__ import annotations

import math
import re

from growth.lsystem import LSystem, Production, RuleError, _SuccessorModule, split_parameters
from growth.lsystem_expr import FUNCTIONS, ExpressionError, compile_expression
from growth.skeleton import TurtleSettings
from growth.word import Module

__all__ = ["parse_lpy", "LPY_TURTLE_MODULES", "LPY_REFUSED_MODULES"]

#: L-Py turtle module -> treesway module (a name that maps to itself is listed too).
LPY_TURTLE_MODULES = {
    "F": "F", "f": "f", "+": "+", "-": "-", "&": "&", "^": "^", "/": "/", "\\": "\\", "|": "|",
    "[": "[", "]": "]", "{": "{", "}": "}", ".": ".", "%": "%", "!": "!", "$": "$", "G": "G",
    "_": "!", "SetWidth": "!", "~l": "~", ";": "'", "SetColor": "'", "IncColor": "'",
    "Left": "+", "TurnLeft": "+", "Right": "-", "TurnRight": "-", "Up": "^", "PitchUp": "^",
    "Down": "&", "PitchDown": "&", "RollL": "\\", "RollLeft": "\\", "RollR": "/", "RollRight": "/",
    "TurnAround": "|", "RollToVert": "$", "@v": "$", "@Ts": "@Ts", "Elasticity": "@Ts", "@Tp": "@Tp",
    "Cut": "%",
}
#: L-Py turtle modules with no treesway equivalent (refused by name).
LPY_REFUSED_MODULES = {
    "@O": "sphere", "@o": "circle", "@c": "circle", "@C": "cylinder", "@b": "box", "@B": "box",
    "@L": "label", "@M": "move-to", "@R": "set heading", "@Gc": "generalized cylinder",
    "@Gs": "generalized cylinder", "@Ge": "generalized cylinder", "@Gr": "generalized cylinder",
    "@D": "scale", "@Dd": "scale", "@Di": "scale", "@g": "surface", ",": "colour decrement",
    "Sphere": "sphere", "Circle": "circle", "Label": "label", "MoveTo": "move-to", "SetHead": "set heading",
    "Frame": "frame", "SetContour": "contour", "StartGC": "generalized cylinder",
    "EndGC": "generalized cylinder", "Pinpoint": "pinpoint", "Surface": "surface",
}
_PARAMETRIC_ONLY = {"_", "SetWidth", "SetColor", "Elasticity", "@Ts", "@Tp"}

_DEG = 180.0 / math.pi
LPY_FUNCTIONS = {
    **{k: FUNCTIONS[k] for k in ("sqrt", "exp", "log", "abs", "floor", "ceil", "min", "max")},
    "pow": (math.pow, 2),
    "sin": (math.sin, 1),
    "cos": (math.cos, 1),
    "tan": (math.tan, 1),
    "asin": (math.asin, 1),
    "acos": (math.acos, 1),
    "atan": (math.atan, 1),
    "atan2": (math.atan2, 2),
    "degrees": (math.degrees, 1),
    "radians": (math.radians, 1),
}
_SECTIONS = {
    "production": "productions",
    "decomposition": "decomposition",
    "interpretation": "homomorphism",
    "homomorphism": "homomorphism",
}
_PY_KEYWORDS = {
    "import", "from", "def", "class", "for", "while", "with", "try", "except", "finally", "return", "yield",
    "global", "nonlocal", "del", "assert", "raise", "lambda", "print", "pass", "break", "continue", "if",
    "elif", "else", "async", "await", "Start", "End", "StartEach", "EndEach", "extern",
}
_NAME = r"[A-Za-z_][A-Za-z0-9_]*"
_ASSIGN_RE = re.compile(rf"^({_NAME})\s*=(?!=)(.*)$")
_HEADER_RE = re.compile(r"^(Axiom|axiom|derivation length|maximum depth|consider|ignore)\s*:(.*)$")


class _Ctx:
    def __init__(self, source: str) -> None:
        self.source = source
        self.constants: dict[str, float] = {"pi": math.pi}
        self.declared: set[str] = set()

    def error(self, message: str, line: int, column: int) -> RuleError:
        return RuleError(message, source=self.source, line=line, column=column)


def _strip_comment(line: str) -> str:
    """Cut a ``#`` comment (strings are refused elsewhere, so any ``#`` starts one)."""
    k = line.find("#")
    return line if k < 0 else line[:k]


# --------------------------------------------------------------------------------------------------
# Expressions (Python spelling -> treesway's expression parser)

_EXPR_TOKEN_RE = re.compile(
    r"\s+|(?P<num>(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?)|(?P<name>[A-Za-z_][A-Za-z0-9_]*)"
    r"|(?P<op>\*\*|<=|>=|==|!=|[-+*/<>(),])|(?P<bad>.)"
)
_BAD_NAMES = {"if", "else", "lambda", "for", "in", "is", "None", "yield", "await"}


def _expression(text: str, line: int, column: int, ctx: _Ctx, names: dict[str, int] | None = None):
    """Compile a Python-spelled arithmetic expression; refuse anything else with its place."""
    out = []
    for m in _EXPR_TOKEN_RE.finditer(text):
        col = column + m.start()
        if m.group("bad") is not None:
            ch = m.group("bad")
            what = {"%": "the '%' operator", "[": "indexing", "]": "indexing", ".": "attribute access",
                    "'": "a string", '"': "a string", "=": "assignment", "{": "a dict or set", "}": "a dict or set",
                    "@": "a decorator or matrix product"}.get(ch, repr(ch))
            raise ctx.error(f"Python construct {what} at {line}:{col} is not supported in an L-Py expression",
                            line, col)
        name = m.group("name")
        if name is not None:
            if name in _BAD_NAMES:
                raise ctx.error(f"Python construct {name!r} at {line}:{col} is not supported in an L-Py expression",
                                line, col)
            if name == "True":
                out.append("1")
                continue
            if name == "False":
                out.append("0")
                continue
        if m.group("op") == "/" and text[m.end():m.end() + 1] == "/":
            raise ctx.error(f"Python construct '//' at {line}:{col} is not supported in an L-Py expression", line, col)
        out.append(m.group())
    try:
        return compile_expression("".join(out), names=names, constants=ctx.constants, functions=LPY_FUNCTIONS)
    except ExpressionError as exc:
        # offsets: the joined text only drops nothing but True/False lengths; report at the start
        raise ctx.error(exc.message, line, column) from None


# --------------------------------------------------------------------------------------------------
# Words


class _RawModule:
    __slots__ = ("name", "params", "column")

    def __init__(self, name, params, column):
        self.name = name
        self.params = params  # [(text, column)]
        self.column = column


_WORD_PUNCT = set("+-&^/\\|[]{}.%!$;,*")


def _scan_word(text: str, line: int, column0: int, ctx: _Ctx, *, balanced: bool = True) -> list[_RawModule]:
    """Split an L-Py word into modules (names are identifiers, ``@X``/``~x`` names or one symbol)."""
    mods: list[_RawModule] = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c.isspace():
            i += 1
            continue
        col = column0 + i
        if c.isalpha() or c == "_":
            j = i + 1
            while j < n and (text[j].isalnum() or text[j] == "_"):
                j += 1
            ident = text[i:j]
            if ident in ctx.declared or ident in LPY_TURTLE_MODULES or ident in LPY_REFUSED_MODULES or len(ident) == 1:
                names = [(ident, col)]
            elif ident in _PY_KEYWORDS:
                raise ctx.error(f"Python statement {ident!r} at {line}:{col} is not supported", line, col)
            else:
                # L-Py reads an undeclared name as one module per letter ("FFA" is F F A)
                if any(not ch.isalpha() for ch in ident):
                    raise ctx.error(
                        f"undeclared module name {ident!r} at {line}:{col}; declare it with 'module {ident}'",
                        line, col,
                    )
                names = [(ch, col + k) for k, ch in enumerate(ident)]
            i = j
        elif c == "@" or c == "~":
            j = i + 1
            while j < n and text[j].isalpha():
                j += 1
            ident = text[i:j]
            # longest known prefix (@Ts, @Gc ...)
            for k in range(len(ident), 1, -1):
                if ident[:k] in LPY_TURTLE_MODULES or ident[:k] in LPY_REFUSED_MODULES:
                    ident = ident[:k]
                    break
            else:
                raise ctx.error(f"unknown L-Py module {ident!r} at {line}:{col}", line, col)
            names = [(ident, col)]
            i += len(ident)
        elif c in _WORD_PUNCT:
            names = [(c, col)]
            i += 1
        elif c == "?":
            raise ctx.error(f"L-Py query module '?' at {line}:{col} is not supported", line, col)
        else:
            raise ctx.error(f"unexpected {c!r} at {line}:{col} in an L-Py word", line, col)
        params: list[tuple[str, int]] = []
        if i < n and text[i] == "(":
            params, j = split_parameters(text, i, column0)
            if j < 0:
                raise ctx.error(f"unclosed '(' at {line}:{column0 + i}", line, column0 + i)
            if len(params) == 1 and not params[0][0].strip():
                params = []
            i = j + 1
        for k, (nm, c2) in enumerate(names):
            mods.append(_RawModule(nm, params if k == len(names) - 1 else [], c2))
    depth = 0
    if balanced:
        for m in mods:
            if m.name == "[":
                depth += 1
            elif m.name == "]":
                depth -= 1
                if depth < 0:
                    raise ctx.error("unbalanced brackets: ']' without a matching '['", line, m.column)
        if depth:
            raise ctx.error("unbalanced brackets: '[' is never closed", line, column0)
    return mods


def _map_module(m: _RawModule, line: int, ctx: _Ctx) -> str:
    if m.name in LPY_REFUSED_MODULES:
        raise ctx.error(
            f"L-Py turtle module {m.name!r} ({LPY_REFUSED_MODULES[m.name]}) at {line}:{m.column} has no "
            f"treesway equivalent",
            line, m.column,
        )
    if m.name in _PARAMETRIC_ONLY and not m.params:
        raise ctx.error(f"L-Py module {m.name!r} without a parameter at {line}:{m.column} is not supported",
                        line, m.column)
    return LPY_TURTLE_MODULES.get(m.name, m.name)


def _successor(text: str, line: int, column0: int, ctx: _Ctx, names: dict[str, int]):
    succ = []
    for m in _scan_word(text, line, column0, ctx):
        sym = _map_module(m, line, ctx)
        exprs = tuple(_expression(t, line, c, ctx, names) for t, c in m.params)
        for e, (t, c) in zip(exprs, m.params):
            if e.is_constant and not math.isfinite(e.value):
                raise ctx.error(f"parameter {t.strip()!r} is not finite", line, c)
        constant = Module(sym, tuple(float(e.value) for e in exprs)) if all(e.is_constant for e in exprs) else None
        succ.append(_SuccessorModule(sym, exprs, m.column, constant))
    return tuple(succ)


# --------------------------------------------------------------------------------------------------
# Rules


def _split_top(text: str, token: str) -> int:
    depth = 0
    for k in range(len(text)):
        ch = text[k]
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
        elif depth == 0 and text.startswith(token, k):
            return k
    return -1


def _predecessor(lhs: str, line: int, column0: int, ctx: _Ctx):
    """``lc < pred > rc`` -> (pred symbol, formal names, left, right, names dict)."""
    if "<<" in lhs or ">>" in lhs:
        k = lhs.find("<<") if "<<" in lhs else lhs.find(">>")
        raise ctx.error(f"L-Py new-style context '<<'/'>>' at {line}:{column0 + k} is not supported", line,
                        column0 + k)
    lt = _split_top(lhs, "<")
    left_text, pred_text, pred_col = "", lhs, column0
    if lt >= 0:
        left_text, pred_text, pred_col = lhs[:lt], lhs[lt + 1:], column0 + lt + 1
    gt = _split_top(pred_text, ">")
    right_text, right_col = "", 0
    if gt >= 0:
        right_text, right_col, pred_text = pred_text[gt + 1:], pred_col + gt + 1, pred_text[:gt]
    pred = _scan_word(pred_text, line, pred_col, ctx, balanced=False)
    if len(pred) != 1:
        raise ctx.error(f"the strict predecessor must be one module, got {pred_text.strip()!r}", line, pred_col)
    left = _scan_word(left_text, line, column0, ctx, balanced=False) if lt >= 0 else []
    right = _scan_word(right_text, line, right_col, ctx, balanced=False) if gt >= 0 else []
    names: dict[str, int] = {}
    groups = []
    for mods in (left, pred, right):
        group = []
        for m in mods:
            formal = []
            for t, c in m.params:
                nm = t.strip()
                if not re.fullmatch(_NAME, nm):
                    raise ctx.error(f"formal parameter must be a name, got {nm!r}", line, c)
                if nm in names:
                    raise ctx.error(f"formal parameter {nm!r} is bound twice in this rule", line, c)
                names[nm] = len(names)
                formal.append(nm)
            sym = "*" if m.name == "*" else _map_module(m, line, ctx) if m.name in "[]" else m.name
            group.append((sym, tuple(formal)))
        groups.append(group)
    (psym, pformal), = groups[1]
    if psym in "[]":
        raise ctx.error("brackets cannot be rewritten", line, pred[0].column)
    return psym, pformal, tuple(groups[0]), tuple(groups[2]), names


_KEYS = iter(range(1 << 62))


def _production(psym, pformal, left, right, condition, successor, line, column, text) -> Production:
    return Production(
        predecessor=psym,
        params=pformal,
        left=left,
        right=right,
        condition=condition,
        successor=successor,
        probability=None,
        line=line,
        column=column,
        text=text,
        key=f"{text}@{next(_KEYS)}",  # every rule and every path of a block is its own rule
    )


def _block_paths(stmts, conds, prefix):
    """Paths through a rule block: list of (condition texts with places, successor pieces)."""
    out = []
    i = 0
    while i < len(stmts):
        kind, arg, place, body = stmts[i]
        if kind == "nproduce":
            prefix = prefix + [(arg, place)]
            i += 1
            continue
        if kind == "produce":
            out.append((conds, prefix + ([(arg, place)] if arg.strip() else [])))
            return out, False
        if kind == "if":
            chain = [stmts[i]]
            i += 1
            while i < len(stmts) and stmts[i][0] in ("elif", "else"):
                chain.append(stmts[i])
                i += 1
            rest = stmts[i:]
            negated = []
            has_else = False
            for ckind, carg, cplace, cbody in chain:
                if ckind == "else":
                    has_else = True
                    branch = conds + negated
                else:
                    branch = conds + negated + [(carg, cplace)]
                sub, falls = _block_paths(cbody + rest, branch, prefix)
                out.extend(sub)
                if ckind != "else":
                    negated = negated + [("not (" + carg + ")", cplace)]
            if not has_else:
                sub, _falls = _block_paths(rest, conds + negated, prefix)
                out.extend(sub)
            return out, False
        raise AssertionError(kind)
    if prefix:
        out.append((conds, prefix))
    return out, True


def _parse_block(lines, start, indent0, ctx):
    """Statements of an indented rule block starting at ``lines[start]``; returns (stmts, next index)."""
    stmts = []
    i = start
    block_indent = None
    while i < len(lines):
        lineno, raw = lines[i]
        text = _strip_comment(raw)
        if not text.strip():
            i += 1
            continue
        ind = len(text) - len(text.lstrip())
        if ind <= indent0:
            break
        if block_indent is None:
            block_indent = ind
        if ind < block_indent:
            break
        if ind > block_indent:
            raise ctx.error(f"unexpected indentation at {lineno}:{ind + 1}", lineno, ind + 1)
        body = text.strip()
        col = ind + 1
        m = re.match(r"^(if|elif)\b(.*?):(.*)$", body)
        if m and _split_top(m.group(2), ":") < 0:
            kind, cond, inline = m.group(1), m.group(2), m.group(3)
            cplace = (lineno, col + len(kind) + 1 + (len(cond) - len(cond.lstrip())))
            if kind == "elif" and (not stmts or stmts[-1][0] not in ("if", "elif")):
                raise ctx.error(f"'elif' at {lineno}:{col} without an 'if' before it", lineno, col)
            if inline.strip():
                sub = [_statement(inline.strip(), lineno, col + body.index(inline.strip()), ctx)]
                i += 1
            else:
                sub, i = _parse_block(lines, i + 1, ind, ctx)
            if not sub:
                raise ctx.error(f"'{kind}' at {lineno}:{col} has an empty body", lineno, col)
            stmts.append((kind, cond.strip(), cplace, sub))
            continue
        m = re.match(r"^else\s*:(.*)$", body)
        if m:
            inline = m.group(1)
            if not stmts or stmts[-1][0] not in ("if", "elif"):
                raise ctx.error(f"'else' at {lineno}:{col} without an 'if' before it", lineno, col)
            if inline.strip():
                sub = [_statement(inline.strip(), lineno, col + body.index(inline.strip()), ctx)]
                i += 1
            else:
                sub, i = _parse_block(lines, i + 1, ind, ctx)
            if not sub:
                raise ctx.error(f"'else' at {lineno}:{col} has an empty body", lineno, col)
            stmts.append(("else", "", (lineno, col), sub))
            continue
        stmts.append(_statement(body, lineno, col, ctx))
        i += 1
    return stmts, i


def _statement(body: str, lineno: int, col: int, ctx):
    m = re.match(r"^(n?produce)\b(.*)$", body)
    if m:
        arg = m.group(2)
        return (m.group(1), arg, (lineno, col + len(m.group(1))), [])
    word = re.match(r"^\S+", body).group()
    raise ctx.error(f"Python statement {word!r} at {lineno}:{col} is not supported in a rule block "
                    f"(only if/elif/else, produce, nproduce)", lineno, col)


# --------------------------------------------------------------------------------------------------


def parse_lpy(text: str, *, source: str = "<lpy>") -> LSystem:
    """Parse the declarative subset of an L-Py file into an LSystem (no Python is run).

    Raises:
        RuleError: a construct outside the subset (naming it and its line:column), or any
            problem the ``.rules`` parser would report.
    """
    if not isinstance(text, str):
        raise TypeError(f"L-Py text must be a str, got {type(text).__name__}")
    ctx = _Ctx(source)
    lines = list(enumerate(text.replace("\r\n", "\n").split("\n"), start=1))
    # module declarations and multi-letter predecessors first (L-Py declares them for the file)
    for lineno, raw in lines:
        s = _strip_comment(raw).strip()
        m = re.match(r"^module\s+(.*)$", s)
        if m:
            for decl in re.finditer(rf"({_NAME})\s*(\([^)]*\))?", m.group(1)):
                ctx.declared.add(decl.group(1))
            continue
        m = re.match(rf"^(?:.*<\s*)?({_NAME})\s*(\([^)]*\))?\s*(?:>.*)?(-->|->|:\s*$)", s)
        if m and len(m.group(1)) > 1 and not _HEADER_RE.match(s) and m.group(1) not in _PY_KEYWORDS:
            ctx.declared.add(m.group(1))
    sections = {"productions": [], "decomposition": [], "homomorphism": []}
    section = None
    group = 0
    ended = False
    directives: dict[str, tuple[str, int, int]] = {}
    i = 0
    while i < len(lines):
        lineno, raw = lines[i]
        text_line = _strip_comment(raw)
        if not text_line.strip():
            i += 1
            continue
        ind = len(text_line) - len(text_line.lstrip())
        body = text_line.strip()
        col = ind + 1
        if ended:
            raise ctx.error(f"Python code after 'endlsystem' at {lineno}:{col} is not supported", lineno, col)
        if '"' in body or "'" in body:
            k = min(p for p in (body.find('"'), body.find("'")) if p >= 0)
            raise ctx.error(f"Python string at {lineno}:{col + k} is not supported", lineno, col + k)
        hm = _HEADER_RE.match(body)
        if hm:
            key = hm.group(1).lower()
            if key in directives:
                raise ctx.error(f"'{hm.group(1)}:' given twice (first on line {directives[key][1]})", lineno, col)
            directives[key] = (hm.group(2), lineno, col + body.index(":") + 1)
            i += 1
            continue
        m = re.match(r"^(production|decomposition|interpretation|homomorphism)\s*:\s*$", body)
        if m:
            section = _SECTIONS[m.group(1)]
            i += 1
            continue
        if body == "endlsystem":
            ended = True
            i += 1
            continue
        m = re.match(r"^group\s+(\d+)\s*:\s*$", body)
        if m:
            group = int(m.group(1))
            i += 1
            continue
        if body == "endgroup":
            group = 0
            i += 1
            continue
        if re.match(r"^module\s", body):
            i += 1
            continue
        am = _ASSIGN_RE.match(body)
        if am and section is None:
            name, expr = am.group(1), am.group(2)
            if name in ctx.constants and name != "pi":
                raise ctx.error(f"constant {name!r} is assigned twice", lineno, col)
            e = _expression(expr, lineno, col + body.index("=") + 1, ctx)
            if not e.is_constant or not math.isfinite(e.value):
                raise ctx.error(f"constant {name!r} must be a finite arithmetic value", lineno, col)
            ctx.constants[name] = float(e.value)
            i += 1
            continue
        if section is not None:
            arrow = _split_top(body, "-->")
            alen = 3
            if arrow < 0:
                arrow = _split_top(body, "->")
                alen = 2
            if arrow >= 0:
                psym, pformal, left, right, names = _predecessor(body[:arrow], lineno, col, ctx)
                succ = _successor(body[arrow + alen:], lineno, col + arrow + alen, ctx, names)
                if group == 0:
                    sections[section].append(
                        _production(psym, pformal, left, right, None, succ, lineno, col, body))
                i += 1
                continue
            if body.endswith(":"):
                psym, pformal, left, right, names = _predecessor(body[:-1], lineno, col, ctx)
                stmts, i = _parse_block(lines, i + 1, ind, ctx)
                if not stmts:
                    raise ctx.error(f"rule block of {psym!r} at {lineno}:{col} is empty", lineno, col)
                paths, _falls = _block_paths(stmts, [], [])
                for conds, pieces in paths:
                    cond = None
                    if conds:
                        ctext = " and ".join(f"({c})" for c, _p in conds)
                        cond = _expression(ctext, conds[-1][1][0], conds[-1][1][1], ctx, names)
                    succ = ()
                    for ptext, (pl, pc) in pieces:
                        succ += _successor(ptext, pl, pc, ctx, names)
                    if group == 0:
                        sections[section].append(
                            _production(psym, pformal, left, right, cond, succ, lineno, col, body))
                continue
        word = re.match(r"^[A-Za-z_]+|^\S", body).group()
        raise ctx.error(f"Python statement {word!r} at {lineno}:{col} is not supported (treesway reads the "
                        f"declarative subset of L-Py, see docs/rules.md)", lineno, col)
    if "axiom" not in directives:
        raise ctx.error("missing 'Axiom:'", 0, 0)
    value, lineno, vcol = directives["axiom"]
    axiom = []
    for m in _scan_word(value, lineno, vcol, ctx):
        sym = _map_module(m, lineno, ctx)
        params = []
        for t, c in m.params:
            e = _expression(t, lineno, c, ctx)
            if not e.is_constant or not math.isfinite(e.value):
                raise ctx.error(f"axiom parameter {t.strip()!r} must be a finite constant", lineno, c)
            params.append(float(e.value))
        axiom.append(Module(sym, tuple(params)))
    if not axiom:
        raise ctx.error("the axiom is empty", lineno, vcol)

    def whole(key):
        if key not in directives:
            return None
        value, ln, vc = directives[key]
        e = _expression(value, ln, vc, ctx)
        v = float(e.value)
        if not e.is_constant or not math.isfinite(v) or v != int(v) or v < 0:
            raise ctx.error(f"'{key}' must be a whole number >= 0, got {value.strip()!r}", ln, vc)
        return int(v)

    def symbols(key):
        value, ln, vc = directives[key]
        out = set()
        for m in _scan_word(value, ln, vc, ctx, balanced=False):
            if m.name in "[]":
                raise ctx.error(f"cannot {key} {m.name!r}", ln, m.column)
            out.add(_map_module(m, ln, ctx) if m.name in LPY_TURTLE_MODULES else m.name)
        return out

    ignore = set()
    if "ignore" in directives:
        ignore = symbols("ignore")
    if "consider" in directives:
        if "ignore" in directives:
            raise ctx.error("give either 'ignore:' or 'consider:', not both", directives["consider"][1], 1)
        consider = symbols("consider")
        every = {m.symbol for m in axiom}
        for sec in sections.values():
            for p in sec:
                every.add(p.predecessor)
                every.update(s.symbol for s in p.successor)
                every.update(s for s, _f in p.left + p.right)
        ignore = every - consider - {"[", "]", "*"}
    max_depth = whole("maximum depth")
    constants = {k: v for k, v in ctx.constants.items() if k != "pi"}
    return LSystem(
        axiom=axiom,
        productions=tuple(sections["productions"]),
        decomposition=tuple(sections["decomposition"]),
        homomorphism=tuple(sections["homomorphism"]),
        ignore=frozenset(ignore),
        constants=constants,
        derivation_length=whole("derivation length") or 0,
        seed=None,
        turtle=TurtleSettings(angle=math.radians(60.0), step=1.0, width=0.1),
        name=re.sub(r"\.lpy$", "", source.replace("\\", "/").rsplit("/", 1)[-1]),
        source=source,
        max_depth=max_depth if max_depth else 64,
    )
