"""L-system rules and parallel rewriting of bracketed words, in the notation of ABOP and cpfg.

The rule-file format is documented in ``docs/rules.md``. In short::

    name: demo
    #define r1 0.9
    angle: 45                    /* degrees at the text edge; TurtleSettings holds radians */
    derivation length: 10
    ignore: + - /
    axiom: A(1,10) b a a
    A(l,w) : l > 0.01 -> !(w)F(l)[&(45)B(l*r1,w)]/(137.5)A(l*r1,w*0.707)
    b < a -> b                   /* context-sensitive */
    B(l,w) -> (0.3) F(l)[+B(l*r1,w)]   /* stochastic alternatives: probabilities sum to 1 */
    B(l,w) -> (0.7) F(l)[-B(l*r1,w)]
    decomposition:
    homomorphism:

Rewriting (``derive``) never touches geometry; the turtle (``growth.turtle``) reads the word.
``load_rules`` also reads L-Py files (``.lpy``, ``growth.lpy``) and cpfg files (``.l``,
``growth.cpfg``). Eligible L-systems are rewritten by ``growth.lsystem_fast``; the rewriter here
is the reference.
"""

from __future__ import annotations

import bisect
import gc
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from growth.lsystem_expr import Expression, ExpressionError, RandomSource, compile_expression
from growth.leafshape import LeafShape
from growth.skeleton import TropismMode, TurtleSettings, WidthMode
from growth.word import Module, format_word

__all__ = [
    "GrowthLimitError",
    "LSystem",
    "Production",
    "RuleError",
    "apply_homomorphism",
    "derive",
    "load_rules",
    "parse_rules",
    "parse_word",
    "DEFAULT_MAX_MODULES",
    "DEFAULT_MAX_STEPS",
    "MAX_RULE_FILE_BYTES",
]

DEFAULT_MAX_MODULES = 2_000_000
#: derive refuses to take more steps than this unless the word reached a fixed point before.
DEFAULT_MAX_STEPS = 100_000
# Decomposition and homomorphism rules are applied recursively (cpfg); this many levels at most.
MAX_RECURSION_DEPTH = 64
_NEW_MODULE = tuple.__new__


class RuleError(ValueError):
    """A problem in rule text (or in deriving from it), with its place.

    Attributes:
        message: what is wrong.
        source: the file name or ``"<rules>"``.
        line: 1-based line number (0 when the problem has no line).
        column: 1-based column number (0 when the problem has no column).
    """

    def __init__(self, message: str, *, source: str = "<rules>", line: int = 0, column: int = 0) -> None:
        self.message = message
        self.source = source
        self.line = line
        self.column = column
        self.unknown_name = False  # set when the problem is a name not (yet) defined
        super().__init__(f"{source}:{line}:{column}: {message}")


class GrowthLimitError(RuleError):
    """The word grew past the module limit; raised while the next word is built, before memory runs out.

    Attributes:
        step: the derivation step (1-based) that overflowed (0 for the axiom's decomposition).
        module_count: how many modules the word held when the limit was hit.
        limit: the limit (``max_modules``).
    """

    def __init__(self, message: str, *, step: int, module_count: int, limit: int, **place) -> None:
        self.step = step
        self.module_count = module_count
        self.limit = limit
        super().__init__(message, **place)


# --------------------------------------------------------------------------------------------------
# Rule data


@dataclass(frozen=True)
class _SuccessorModule:
    symbol: str
    params: tuple[Expression, ...]
    column: int
    # The finished module when every parameter is constant (shared: modules are immutable).
    constant: Module | None


@dataclass(frozen=True)
class Production:
    """One production (or decomposition / homomorphism rule), compiled.

    Attributes:
        predecessor: the strict predecessor's symbol.
        params: formal parameter names of the strict predecessor.
        left: left context, a tuple of (symbol, formal parameter names); empty if none.
        right: right context, a tuple of (symbol, formal parameter names); may hold ``[``/``]``.
        condition: the condition, or None (no condition, or ``*``).
        successor: the successor modules with compiled parameter expressions.
        probability: the probability of this alternative, or None for a deterministic production.
        line: 1-based line in the rule text.
        column: 1-based column of the rule's first character.
        text: the rule's source text.
    """

    predecessor: str
    params: tuple[str, ...]
    left: tuple[tuple[str, tuple[str, ...]], ...]
    right: tuple[tuple[str, tuple[str, ...]], ...]
    condition: Expression | None
    successor: tuple[_SuccessorModule, ...]
    probability: float | None
    line: int
    column: int
    text: str
    key: str = field(default="", repr=False)
    ops: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # Flat emit program of the successor: (0, run of finished modules) | (1, sym, f0) |
        # (2, sym, f0, f1) | (3, sym, fns); the f's are the expressions' evaluators.
        ops = []
        run: list[Module] = []
        for item in self.successor:
            if item.constant is not None:
                run.append(item.constant)
                continue
            if run:
                ops.append((0, tuple(run)))
                run = []
            fns = tuple(e.evaluate for e in item.params)
            if len(fns) == 1:
                ops.append((1, item.symbol, fns[0]))
            elif len(fns) == 2:
                ops.append((2, item.symbol, fns[0], fns[1]))
            else:
                ops.append((3, item.symbol, fns))
        if run:
            ops.append((0, tuple(run)))
        object.__setattr__(self, "ops", tuple(ops))

    @property
    def is_context_sensitive(self) -> bool:
        return bool(self.left or self.right)


class _Group:
    """Productions sharing predecessor, contexts and condition: stochastic alternatives (or one)."""

    __slots__ = (
        "symbol",
        "arity",
        "left",
        "right",
        "contextual",
        "condition",
        "alternatives",
        "cumulative",
        "line",
        "column",
    )

    def __init__(self, first: Production) -> None:
        self.symbol = first.predecessor
        self.arity = len(first.params)
        self.left = tuple((s, len(p)) for s, p in first.left)
        self.right = tuple((s, len(p)) for s, p in first.right)
        self.contextual = bool(first.left or first.right)
        self.condition = first.condition.evaluate if first.condition is not None else None
        self.alternatives: list[Production] = [first]
        self.cumulative: list[float] = []
        self.line = first.line
        self.column = first.column


@dataclass(frozen=True)
class _Table:
    """Productions indexed by predecessor symbol: symbol -> groups in file order."""

    index: dict[str, tuple[_Group, ...]]
    contextual: bool
    # symbol -> (arity, ops, group) where the symbol's only rule is context-free, unconditional and
    # deterministic: the fast path of the rewriter.
    simple: dict = field(default_factory=dict)

    @classmethod
    def build(cls, productions: tuple[Production, ...], source: str) -> "_Table":
        groups: dict[str, _Group] = {}
        order: list[_Group] = []
        for p in productions:
            g = groups.get(p.key)
            if g is None:
                g = _Group(p)
                groups[p.key] = g
                order.append(g)
            else:
                g.alternatives.append(p)
        for g in order:
            alts = g.alternatives
            if len(alts) == 1 and alts[0].probability is None:
                g.cumulative = [1.0]
                continue
            missing = [p for p in alts if p.probability is None]
            if missing:
                # All deterministic: the later copy could never apply. Mixed: name the one lacking (p).
                p = alts[1] if len(missing) == len(alts) else missing[0]
                other = alts[0] if alts[0] is not p else alts[1]
                raise RuleError(
                    f"rule has the same predecessor, context and condition as line {other.line} "
                    f"but no probability; give every alternative a probability '(p)' after '->'",
                    source=source,
                    line=p.line,
                    column=p.column,
                )
            total = math.fsum(p.probability for p in alts)
            if abs(total - 1.0) > 1e-6:
                lines = ", ".join(str(p.line) for p in alts)
                raise RuleError(
                    f"probabilities of the alternatives for {alts[0].text.split('->')[0].strip()!r} "
                    f"(lines {lines}) sum to {total:.6g}, not 1",
                    source=source,
                    line=alts[0].line,
                    column=alts[0].column,
                )
            acc, cum = 0.0, []
            for p in alts:
                acc += p.probability
                cum.append(acc / total)
            cum[-1] = 1.0
            g.cumulative = cum
        index: dict[str, list[_Group]] = {}
        for g in order:
            index.setdefault(g.symbol, []).append(g)
        simple = {}
        for sym, groups_of in index.items():
            if len(groups_of) == 1:
                g = groups_of[0]
                if not g.contextual and g.condition is None and len(g.alternatives) == 1:
                    simple[sym] = (g.arity, g.alternatives[0].ops, g)
        return cls({s: tuple(v) for s, v in index.items()}, any(g.contextual for g in order), simple)


@dataclass(eq=False)
class LSystem:
    """A parsed L-system: axiom, rules, and the turtle settings that draw its words.

    Attributes:
        axiom: the starting word.
        productions: rewriting rules applied in parallel at every derivation step.
        decomposition: rules applied recursively after every step (and to the axiom), as in cpfg.
        homomorphism: interpretation rules applied recursively by ``apply_homomorphism`` only.
        ignore: symbols skipped when matching contexts.
        constants: ``#define`` constants, name -> value.
        derivation_length: default number of derivation steps.
        seed: default seed of stochastic choices (None: fresh entropy each derivation).
        turtle: settings of the 3D turtle (angle in radians, lengths in metres).
        name: short name.
        description: one-line description.
        source: where the rules came from (file name or ``"<rules>"``), used in error messages.
        max_depth: levels of recursion of decomposition/homomorphism rules (cpfg's
            ``maximum depth``), at most ``MAX_RECURSION_DEPTH``.
    """

    axiom: list[Module]
    productions: tuple[Production, ...] = ()
    decomposition: tuple[Production, ...] = ()
    homomorphism: tuple[Production, ...] = ()
    ignore: frozenset[str] = frozenset()
    constants: dict[str, float] = field(default_factory=dict)
    derivation_length: int = 0
    seed: int | None = None
    turtle: TurtleSettings = field(default_factory=TurtleSettings)
    name: str = ""
    description: str = ""
    source: str = "<rules>"
    random_source: RandomSource = field(default_factory=RandomSource, repr=False)
    max_depth: int = MAX_RECURSION_DEPTH

    def __post_init__(self) -> None:
        self.axiom = [m if isinstance(m, Module) else Module(*m) for m in self.axiom]
        self.ignore = frozenset(self.ignore)
        if not isinstance(self.derivation_length, int) or self.derivation_length < 0:
            raise ValueError(f"LSystem.derivation_length must be an int >= 0, got {self.derivation_length!r}")
        for p in self.decomposition + self.homomorphism:
            if p.is_context_sensitive:
                raise RuleError(
                    "decomposition and homomorphism rules must be context-free",
                    source=self.source,
                    line=p.line,
                    column=p.column,
                )
        self._production_table = _Table.build(tuple(self.productions), self.source)
        self._decomposition_table = _Table.build(tuple(self.decomposition), self.source)
        self._homomorphism_table = _Table.build(tuple(self.homomorphism), self.source)
        self._has_cut = any(m.symbol == "%" for m in self.axiom) or any(
            s.symbol == "%" for p in self.productions + self.decomposition for s in p.successor
        )
        from growth.lsystem_fast import plan_for

        self._fast_plan = plan_for(self)

    @property
    def is_stochastic(self) -> bool:
        """True if some rule has probabilistic alternatives or uses ``ran``/``nran``."""
        rules = self.productions + self.decomposition + self.homomorphism
        return self.random_source.used or any(p.probability is not None for p in rules)


# --------------------------------------------------------------------------------------------------
# Derivation


def _as_generator(rng, seed) -> np.random.Generator:
    if rng is None:
        rng = seed
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer)):
        return np.random.default_rng(rng)
    raise TypeError(f"rng must be a numpy.random.Generator, an int seed or None, got {type(rng).__name__}")


def _bracket_match(word) -> list[int]:
    """For every ``[`` the index of its ``]`` and vice versa; -1 elsewhere (or unmatched)."""
    match = [-1] * len(word)
    stack = []
    push, pop = stack.append, stack.pop
    for i, m in enumerate(word):
        s = m[0]
        if s == "[":
            push(i)
        elif s == "]" and stack:
            j = pop()
            match[i] = j
            match[j] = i
    return match


def _bind_context(g: _Group, word, i: int, match: list[int], ignore: frozenset) -> tuple | None:
    """Match ``g``'s contexts around ``word[i]``; return the bound parameters or None.

    A ``*`` in a context matches any one module (cpfg), found with the same skipping rules.

    Left context (ABOP p.32, cpfg): walking left, skip ignored symbols and ``[`` (moving from a
    branch to its mother), and skip whole ``[...]`` branches met at their ``]``.
    Right context: walking right, skip ignored symbols and lateral ``[...]`` branches; a ``]`` ends
    the branch and fails the match. A ``[`` in the pattern must meet ``[``; a ``]`` in the pattern
    skips to the end of the current branch.
    """
    values: list[float] = []
    if g.left:
        left_values = []
        k = i - 1
        for sym, arity in reversed(g.left):
            while k >= 0:
                s = word[k][0]
                if s in ignore or s == "[":
                    k -= 1
                elif s == "]":
                    k = match[k] - 1 if match[k] >= 0 else -1
                else:
                    break
            if k < 0:
                return None
            m = word[k]
            if sym == "*":  # wildcard: any module, nothing bound
                k -= 1
                continue
            if m[0] != sym or len(m[1]) != arity:
                return None
            left_values.append(m[1])
            k -= 1
        for params in reversed(left_values):
            values.extend(params)
    values.extend(word[i][1])
    if g.right:
        n = len(word)
        k = i + 1
        for sym, arity in g.right:
            if sym == "[":
                while k < n and word[k][0] in ignore:
                    k += 1
                if k >= n or word[k][0] != "[":
                    return None
                k += 1
                continue
            if sym == "]":
                depth = 0
                while k < n:
                    s = word[k][0]
                    if s == "[":
                        depth += 1
                    elif s == "]":
                        if depth == 0:
                            break
                        depth -= 1
                    k += 1
                if k >= n:
                    return None
                k += 1
                continue
            while k < n:
                s = word[k][0]
                if s in ignore:
                    k += 1
                elif s == "[":
                    k = match[k] + 1 if match[k] >= 0 else n
                else:
                    break
            if k >= n:
                return None
            m = word[k]
            if sym == "*":  # wildcard: any module (not the ']' that ends the branch), nothing bound
                if m[0] == "]":
                    return None
                k += 1
                continue
            if m[0] != sym or len(m[1]) != arity:
                return None
            values.extend(m[1])
            k += 1
    return tuple(values)


def _emit(p: Production, env: tuple, out: list) -> None:
    append = out.append
    for op in p.ops:
        kind = op[0]
        if kind == 0:
            out.extend(op[1])
        elif kind == 1:
            append(_NEW_MODULE(Module, (op[1], (op[2](env),))))
        elif kind == 2:
            append(_NEW_MODULE(Module, (op[1], (op[2](env), op[3](env)))))
        else:
            append(_NEW_MODULE(Module, (op[1], tuple([f(env) for f in op[2]]))))


def _rewrite_step(ls: LSystem, table: _Table, word, *, step: int, max_modules: int, what: str):
    """One parallel rewriting step of ``word`` with ``table``.

    Returns:
        (new word, the last rule group applied or None when no rule applied).
    """
    index = table.index
    get = index.get
    ignore = ls.ignore
    rs = ls.random_source
    match = _bracket_match(word) if table.contextual else None
    simple_get = table.simple.get
    out: list = []
    append = out.append
    extend = out.extend
    new = _NEW_MODULE
    module = Module
    g = None
    applied = None
    i = 0
    try:
        for i, m in enumerate(word):
            sym = m[0]
            fast = simple_get(sym)
            if fast is not None:
                params = m[1]
                if fast[0] != len(params):
                    append(m)
                    continue
                g = applied = fast[2]
                env = params
                # inlined _emit (the hot loop)
                for op in fast[1]:
                    kind = op[0]
                    if kind == 0:
                        extend(op[1])
                    elif kind == 1:
                        append(new(module, (op[1], (op[2](env),))))
                    elif kind == 2:
                        append(new(module, (op[1], (op[2](env), op[3](env)))))
                    else:
                        append(new(module, (op[1], tuple([f(env) for f in op[2]]))))
                if len(out) > max_modules:
                    raise _runaway(ls, g.alternatives[0], step, len(out), max_modules)
                continue
            groups = get(sym)
            if groups is None:
                append(m)
                continue
            params = m[1]
            for g in groups:
                if g.arity != len(params):
                    continue
                if g.contextual:
                    env = _bind_context(g, word, i, match, ignore)
                    if env is None:
                        continue
                else:
                    env = params
                if g.condition is not None and not g.condition(env):
                    continue
                alts = g.alternatives
                p = alts[0] if len(alts) == 1 else alts[bisect.bisect_right(g.cumulative, rs.random())]
                _emit(p, env, out)
                applied = g
                if len(out) > max_modules:
                    raise _runaway(ls, p, step, len(out), max_modules)
                break
            else:
                append(m)
    except GrowthLimitError:
        raise
    except (ZeroDivisionError, ValueError, OverflowError, TypeError) as exc:
        reason = "division by zero" if isinstance(exc, ZeroDivisionError) else str(exc)
        line, column = (g.line, g.column) if g is not None else (0, 0)
        raise RuleError(
            f"{reason} in the {what} rule at derivation step {step}, applied to module "
            f"{format_word([word[i]])} (word position {i})",
            source=ls.source,
            line=line,
            column=column,
        ) from exc
    if len(out) > max_modules:
        raise GrowthLimitError(
            f"runaway growth: at derivation step {step} the word reached {len(out)} modules, "
            f"over the limit max_modules={max_modules}",
            step=step,
            module_count=len(out),
            limit=max_modules,
            source=ls.source,
        )
    return out, applied


def _rewrite_recursive(ls: LSystem, table: _Table, word, *, step: int, max_modules: int, what: str) -> list:
    """Apply context-free rules recursively (cpfg decomposition/homomorphism) until none applies."""
    if not table.index:
        return list(word)
    index = table.index
    current = list(word)
    for _depth in range(ls.max_depth + 1):
        if not any(m[0] in index for m in current):
            return current
        current, applied = _rewrite_step(ls, table, current, step=step, max_modules=max_modules, what=what)
        if applied is None:
            return current
    raise RuleError(
        f"{what} rule for {applied.symbol!r} still applies after {ls.max_depth} levels of recursion "
        f"(does it keep producing its own predecessor?)",
        source=ls.source,
        line=applied.line,
        column=applied.column,
    )


def _cut_kept(word) -> list[int]:
    """Indexes of the modules that survive the ``%`` cut (each ``%`` removes the rest of its branch,
    up to, not including, the closing ``]``)."""
    keep = []
    append = keep.append
    n = len(word)
    k = 0
    while k < n:
        if word[k][0] != "%":
            append(k)
            k += 1
            continue
        depth = 0
        k += 1
        while k < n:
            s = word[k][0]
            if s == "[":
                depth += 1
            elif s == "]":
                if depth == 0:
                    break
                depth -= 1
            k += 1
    return keep


def _apply_cut(word) -> list:
    """Remove each ``%`` and the rest of its branch (up to, not including, the closing ``]``)."""
    return [word[k] for k in _cut_kept(word)]



def _runaway(ls: "LSystem", p: "Production", step: int, count: int, limit: int) -> "GrowthLimitError":
    """The error for a word that outgrew ``max_modules`` while rule ``p`` was being applied."""
    return GrowthLimitError(
        f"runaway growth: at derivation step {step} the word reached {count} modules, "
        f"over the limit max_modules={limit} (last rule applied: line {p.line}); "
        f"lower the derivation length or raise max_modules",
        step=step,
        module_count=count,
        limit=limit,
        source=ls.source,
        line=p.line,
        column=p.column,
    )

def derive(
    lsystem: LSystem,
    *,
    steps: int | None = None,
    rng: np.random.Generator | int | None = None,
    max_modules: int = DEFAULT_MAX_MODULES,
    progress: Callable[[int, int], None] | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
) -> list[Module]:
    """Rewrite the axiom ``steps`` times in parallel.

    Each step applies the productions to every module at once (first matching rule in file order;
    a module without a matching rule is copied), then applies the decomposition rules recursively,
    then the cut symbol ``%`` (removes the rest of its branch). Decomposition and cut are applied to
    the axiom too, before the first step.

    Args:
        lsystem: the rules.
        steps: number of derivation steps; defaults to ``lsystem.derivation_length``.
        rng: random source for stochastic rules and ``ran``/``nran``; defaults to ``lsystem.seed``.
        max_modules: the word may not grow past this many modules.
        progress: called as ``progress(step, module_count)`` after every step (for progress bars).
        max_steps: a derivation longer than this raises ``GrowthLimitError`` at step ``max_steps``,
            unless the word reached a fixed point before: a step that changes nothing in a
            deterministic L-system ends the derivation at once (every further step is the same).

    Returns:
        The derived word.

    Raises:
        GrowthLimitError: the word would grow past ``max_modules`` (raised while it is built), or
            the derivation would take more than ``max_steps`` steps.
        RuleError: an expression failed (division by zero, math domain), naming the rule's line and
            the step.
    """
    if not isinstance(lsystem, LSystem):
        raise TypeError(f"lsystem must be an LSystem (see parse_rules/load_rules), got {type(lsystem).__name__}")
    if steps is None:
        steps = lsystem.derivation_length
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
        raise ValueError(f"steps must be an int >= 0, got {steps!r}")
    if isinstance(max_modules, bool) or not isinstance(max_modules, (int, np.integer)) or max_modules < 1:
        raise ValueError(f"max_modules must be an int >= 1, got {max_modules!r}")
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise ValueError(f"max_steps must be an int >= 1, got {max_steps!r}")
    lsystem.random_source.reset(_as_generator(rng, lsystem.seed))
    # The word is millions of small tuples that can hold no reference cycles: pausing the cyclic
    # collector while it is built avoids repeated full scans of it (about 1.5x faster).
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        return _derive(lsystem, int(steps), int(max_modules), progress, int(max_steps))
    finally:
        if gc_was_enabled:
            gc.enable()


#: use growth.lsystem_fast for the L-systems it takes (tests switch it off to compare with the reference)
USE_FAST_PATHS = True


def _limit_error(lsystem: LSystem, steps: int):
    def build(step, count, limit, place, steps_limit=False):
        if steps_limit:
            return GrowthLimitError(
                f"the derivation length {steps} is over the limit max_steps={limit} and the word still "
                f"changes at step {limit} ({count} modules); lower the derivation length",
                step=step, module_count=count, limit=limit, source=lsystem.source,
            )
        line, column = place if place else (0, 0)
        return GrowthLimitError(
            f"runaway growth: at derivation step {step} the word reached {count} modules, "
            f"over the limit max_modules={limit} (last rule applied: line {line}); "
            f"lower the derivation length or raise max_modules",
            step=step, module_count=count, limit=limit, source=lsystem.source, line=line, column=column,
        )

    return build


def _derive(lsystem: LSystem, steps: int, max_modules: int, progress, max_steps: int) -> list[Module]:
    plan = lsystem._fast_plan
    if plan is not None and USE_FAST_PATHS and len(lsystem.axiom) <= max_modules:
        from growth.lsystem_fast import derive_fast

        word = derive_fast(lsystem, plan, steps, max_modules, progress, max_steps, _limit_error(lsystem, steps))
        if word is not None:
            return word
    prod = lsystem._production_table
    decomp = lsystem._decomposition_table
    word = list(lsystem.axiom)
    if len(word) > max_modules:
        raise GrowthLimitError(
            f"the axiom holds {len(word)} modules, over the limit max_modules={max_modules}",
            step=0,
            module_count=len(word),
            limit=max_modules,
            source=lsystem.source,
        )
    if decomp.index:
        word = _rewrite_recursive(lsystem, decomp, word, step=0, max_modules=max_modules, what="decomposition")
    if lsystem._has_cut:
        word = _apply_cut(word)
    deterministic = not lsystem.is_stochastic
    for step in range(1, steps + 1):
        if step > max_steps:
            raise GrowthLimitError(
                f"the derivation length {steps} is over the limit max_steps={max_steps} and the word still "
                f"changes at step {max_steps} ({len(word)} modules); lower the derivation length",
                step=step,
                module_count=len(word),
                limit=max_steps,
                source=lsystem.source,
            )
        before = word
        if prod.index:
            word, _applied = _rewrite_step(lsystem, prod, word, step=step, max_modules=max_modules, what="production")
        if decomp.index:
            word = _rewrite_recursive(lsystem, decomp, word, step=step, max_modules=max_modules, what="decomposition")
        if lsystem._has_cut:
            word = _apply_cut(word)
        if progress is not None:
            progress(step, len(word))
        if deterministic and (word is before or (len(word) == len(before) and word == before)):
            # a fixed point: every further step gives this word again
            if progress is not None and step < steps:
                progress(steps, len(word))
            break
    return word


def apply_homomorphism(
    lsystem: LSystem,
    word: list[Module],
    *,
    rng: np.random.Generator | int | None = None,
    max_modules: int = DEFAULT_MAX_MODULES,
) -> list[Module]:
    """Apply the homomorphism (interpretation) rules recursively to ``word``; the word is not changed.

    Args:
        lsystem: the rules.
        word: a derived word.
        rng: random source for stochastic homomorphism rules; defaults to ``lsystem.seed``.
        max_modules: the result may not grow past this many modules.
    """
    if not lsystem._homomorphism_table.index:
        return list(word)
    lsystem.random_source.reset(_as_generator(rng, lsystem.seed))
    return _rewrite_recursive(
        lsystem, lsystem._homomorphism_table, word, step=0, max_modules=max_modules, what="homomorphism"
    )


# --------------------------------------------------------------------------------------------------
# Parsing


@dataclass
class _RawModule:
    symbol: str
    params: list[tuple[str, int]]  # (text, 1-based column of the text's first char)
    column: int


def _scan_modules(text: str, column0: int, place: dict, *, allow_unbalanced: bool = False) -> list[_RawModule]:
    """Split word text into modules. ``column0`` is the 1-based column of ``text[0]``."""
    modules: list[_RawModule] = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c.isspace():
            i += 1
            continue
        if c in "(),":
            raise RuleError(
                f"unexpected {c!r}: parameters must follow a module symbol directly, as in F(1)",
                line=place["line"],
                column=column0 + i,
                source=place["source"],
            )
        col = column0 + i
        if c == "@":
            c = _at_name(text, i)
        i += len(c)
        params: list[tuple[str, int]] = []
        if i < n and text[i] == "(":
            params, j = split_parameters(text, i, column0)
            if j < 0:
                raise RuleError(
                    f"unclosed '(' after module {c!r}", line=place["line"], column=column0 + i, source=place["source"]
                )
            for ptext, pcol in params:
                if not ptext.strip():
                    raise RuleError(
                        f"empty parameter in module {c!r}", line=place["line"], column=pcol, source=place["source"]
                    )
            i = j + 1
        modules.append(_RawModule(c, params, col))
    if not allow_unbalanced:
        stack = []
        for m in modules:
            if m.symbol == "[":
                stack.append(m)
            elif m.symbol == "]":
                if not stack:
                    raise RuleError(
                        "unbalanced brackets: ']' without a matching '['",
                        line=place["line"],
                        column=m.column,
                        source=place["source"],
                    )
                stack.pop()
        if stack:
            raise RuleError(
                "unbalanced brackets: '[' is never closed",
                line=place["line"],
                column=stack[-1].column,
                source=place["source"],
            )
    return modules


#: multi-character turtle modules of the rule text (cpfg/L-Py spelling): elasticity, tropism, ``$``.
AT_MODULES = ("@Ts", "@Tp", "@v")


def split_parameters(text: str, i: int, column0: int = 0) -> tuple[list[tuple[str, int]], int]:
    """The top-level comma-separated parameters of the parenthesis opening at ``text[i]``.

    Returns ``([(parameter text, column), ...], index of the closing ')')``; the index is -1 when the
    parenthesis is never closed. Columns are ``column0`` + the parameter's index in ``text``.
    """
    params: list[tuple[str, int]] = []
    depth, start, j, n = 0, i + 1, i, len(text)
    while j < n:
        ch = text[j]
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
            if depth == 0:
                params.append((text[start:j], column0 + start))
                return params, j
        elif ch == "," and depth == 1:
            params.append((text[start:j], column0 + start))
            start = j + 1
        j += 1
    return params, -1


def _at_name(text: str, i: int) -> str:
    """The module starting with ``@`` at ``text[i]``: one of AT_MODULES, else the plain ``@``."""
    for name in AT_MODULES:
        if text.startswith(name, i):
            return name
    return text[i]


def _expression(text: str, column: int, place: dict, **kw) -> Expression:
    try:
        return compile_expression(text, **kw)
    except ExpressionError as exc:
        err = RuleError(exc.message, source=place["source"], line=place["line"], column=column + exc.offset)
        err.unknown_name = exc.message.startswith("unknown identifier")
        raise err from None


_DIRECTIVE_RE = re.compile(r"^\s*([A-Za-z][A-Za-z ]*?)\s*:(.*)$")
_HASH_WORD_RE = re.compile(r"#([A-Za-z_][A-Za-z0-9_]*)")
_DIRECTIVE_ALIASES = {"colour increment": "color increment"}
_DIRECTIVES = {
    "consider",
    "up axis",
    "tropism mode",
    "width increment",
    "color increment",
    "colour increment",
    "leaf size",
    "leaf shape",
    "maximum depth",
    "name",
    "description",
    "angle",
    "step",
    "width",
    "width mode",
    "pipe exponent",
    "tip radius",
    "tropism",
    "elasticity",
    "heading",
    "left",
    "derivation length",
    "seed",
    "ignore",
    "axiom",
    "productions",
    "decomposition",
    "homomorphism",
}
_SECTIONS = {"productions", "decomposition", "homomorphism"}
_SECTION_RULE = {"productions": "production", "decomposition": "decomposition rule", "homomorphism": "homomorphism rule"}
_IDENT_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def _iter_lines(text: str, source: str):
    """Yield ``(line number, line)`` with ``/* ... */`` comments blanked (columns kept), lazily.

    Lines are cut one at a time, so a parser that stops at an error on line 3 never touches the
    rest of a large file. ``#`` lines are kept: the parser tells directives from comments.
    """
    n = len(text)
    pos = 0
    lineno = 0
    in_comment = False
    start_place = (0, 0)
    while pos <= n:
        end = text.find("\n", pos)
        if end < 0:
            end = n
        line = text[pos:end]
        if line.endswith("\r"):
            line = line[:-1]
        lineno += 1
        if in_comment or "/*" in line:
            parts = []
            k = 0
            while k < len(line):
                if in_comment:
                    close = line.find("*/", k)
                    if close < 0:
                        parts.append(" " * (len(line) - k))
                        k = len(line)
                    else:
                        parts.append(" " * (close + 2 - k))
                        k = close + 2
                        in_comment = False
                else:
                    open_ = line.find("/*", k)
                    if open_ < 0:
                        parts.append(line[k:])
                        k = len(line)
                    else:
                        parts.append(line[k:open_])
                        start_place = (lineno, open_ + 1)
                        k = open_ + 2
                        parts.append("  ")
                        in_comment = True
            line = "".join(parts)
        yield lineno, line
        pos = end + 1
    if in_comment:
        raise RuleError("comment '/*' is never closed with '*/'", source=source, line=start_place[0],
                        column=start_place[1])


def _blank_comments(text: str, source: str) -> list[str]:
    """All lines of ``text`` with ``/* ... */`` comments blanked (columns kept)."""
    return [line for _n, line in _iter_lines(text, source)]


def _split_top(text: str, sep: str) -> int:
    """Index of the first ``sep`` outside parentheses in ``text``, or -1."""
    depth = 0
    for k, ch in enumerate(text):
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
        elif ch == sep and depth == 0:
            return k
    return -1


def _formal(raw: _RawModule, place: dict) -> tuple[str, ...]:
    names = []
    for ptext, pcol in raw.params:
        name = ptext.strip()
        if not _IDENT_RE.match(name):
            raise RuleError(
                f"formal parameter of {raw.symbol!r} must be a name, got {name!r}",
                source=place["source"],
                line=place["line"],
                column=pcol + (len(ptext) - len(ptext.lstrip())),
            )
        names.append(name)
    return tuple(names)


def _parse_production(
    body: str, column0: int, place: dict, constants: dict, random_source: RandomSource, arrow: int, arrow_len: int
) -> tuple[Production, list[tuple[str, int, int]]]:
    """Parse ``lc < pred > rc : cond -> (p) successor``; return the rule and its successor modules' arities."""
    src = place["source"]
    lhs = body[:arrow]
    rhs = body[arrow + arrow_len :]
    rhs_col = column0 + arrow + arrow_len
    # condition
    colon = _split_top(lhs, ":")
    cond_text, cond_col = None, 0
    if colon >= 0:
        cond_text = lhs[colon + 1 :]
        cond_col = column0 + colon + 1
        lhs = lhs[:colon]
    lt = _split_top(lhs, "<")
    left_text, left_col = "", column0
    if lt >= 0:
        left_text = lhs[:lt]
        pred_text = lhs[lt + 1 :]
        pred_col = column0 + lt + 1
    else:
        pred_text = lhs
        pred_col = column0
    gt = _split_top(pred_text, ">")
    right_text, right_col = "", 0
    if gt >= 0:
        right_text = pred_text[gt + 1 :]
        right_col = pred_col + gt + 1
        pred_text = pred_text[:gt]
    pred_mods = _scan_modules(pred_text, pred_col, place, allow_unbalanced=True)
    if len(pred_mods) != 1:
        col = pred_mods[1].column if len(pred_mods) > 1 else pred_col
        raise RuleError(
            f"the strict predecessor must be exactly one module, got {len(pred_mods)} in {pred_text.strip()!r}",
            source=src,
            line=place["line"],
            column=col,
        )
    pred = pred_mods[0]
    if pred.symbol in "[]":
        raise RuleError("brackets cannot be rewritten", source=src, line=place["line"], column=pred.column)
    left_mods = _scan_modules(left_text, left_col, place, allow_unbalanced=True) if lt >= 0 else []
    if lt >= 0 and not left_mods:
        raise RuleError("empty left context before '<'", source=src, line=place["line"], column=column0 + lt)
    for m in left_mods:
        if m.symbol in "[]":
            raise RuleError(
                "brackets are not allowed in a left context (it skips whole branches by itself)",
                source=src,
                line=place["line"],
                column=m.column,
            )
    right_mods = _scan_modules(right_text, right_col, place, allow_unbalanced=True) if gt >= 0 else []
    if gt >= 0 and not right_mods:
        raise RuleError("empty right context after '>'", source=src, line=place["line"], column=pred_col + gt)
    names: dict[str, int] = {}
    left = []
    right = []
    for group, mods in ((left, left_mods), (None, [pred]), (right, right_mods)):
        for m in mods:
            if m.symbol in "[]" and m.params:
                raise RuleError("brackets take no parameters", source=src, line=place["line"], column=m.column)
            if m.symbol == "*" and group is not None and m.params:
                raise RuleError(
                    "the wildcard '*' in a context matches any module and takes no parameters",
                    source=src,
                    line=place["line"],
                    column=m.column,
                )
            formal = _formal(m, place)
            for nm, (_t, pcol) in zip(formal, m.params):
                if nm in names:
                    raise RuleError(
                        f"formal parameter {nm!r} is bound twice in this rule",
                        source=src,
                        line=place["line"],
                        column=pcol,
                    )
                if nm in constants:
                    raise RuleError(
                        f"formal parameter {nm!r} hides the constant of the same name",
                        source=src,
                        line=place["line"],
                        column=pcol,
                    )
                names[nm] = len(names)
            if group is not None:
                group.append((m.symbol, formal))
    pred_formal = _formal(pred, place)
    condition = None
    if cond_text is not None:
        stripped = cond_text.strip()
        if not stripped:
            raise RuleError("empty condition after ':'", source=src, line=place["line"], column=cond_col)
        if stripped != "*":
            condition = _expression(cond_text, cond_col, place, names=names, constants=constants, random_source=random_source)
    # probability prefix "(p)"
    probability = None
    stripped_rhs = rhs.lstrip()
    lead = len(rhs) - len(stripped_rhs)
    if stripped_rhs.startswith("("):
        depth = 0
        close = -1
        for k, ch in enumerate(stripped_rhs):
            if ch == "(":
                depth += 1
            elif ch == ")":
                depth -= 1
                if depth == 0:
                    close = k
                    break
        if close < 0:
            raise RuleError("unclosed '(' of the probability", source=src, line=place["line"], column=rhs_col + lead)
        ptext = stripped_rhs[1:close]
        pcol = rhs_col + lead + 1
        pexpr = _expression(ptext, pcol, place, names=names, constants=constants)
        if not pexpr.is_constant:
            raise RuleError("a probability must be a constant expression", source=src, line=place["line"], column=pcol)
        probability = float(pexpr.value)
        if not (0.0 <= probability <= 1.0) or not math.isfinite(probability):
            raise RuleError(
                f"probability must lie in [0, 1], got {probability:g}", source=src, line=place["line"], column=pcol
            )
        rhs_col = rhs_col + lead + close + 1
        rhs = stripped_rhs[close + 1 :]
    succ_mods = _scan_modules(rhs, rhs_col, place)
    successor = []
    arities = []
    for m in succ_mods:
        exprs = tuple(
            _expression(pt, pc, place, names=names, constants=constants, random_source=random_source)
            for pt, pc in m.params
        )
        if m.symbol in "[]" and exprs:
            raise RuleError("brackets take no parameters", source=src, line=place["line"], column=m.column)
        constant = None
        for e, (pt, pc) in zip(exprs, m.params):
            if e.is_constant and not math.isfinite(e.value):
                raise RuleError(
                    f"parameter {pt.strip()!r} of module {m.symbol!r} is not finite ({float(e.value):g})",
                    source=src,
                    line=place["line"],
                    column=pc + len(pt) - len(pt.lstrip()),
                )
        if all(e.is_constant for e in exprs):
            constant = Module(m.symbol, tuple(float(e.value) for e in exprs))
        successor.append(_SuccessorModule(m.symbol, exprs, m.column, constant))
        arities.append((m.symbol, len(exprs), m.column))
    key = re.sub(r"\s+", "", body[:arrow])
    prod = Production(
        predecessor=pred.symbol,
        params=pred_formal,
        left=tuple(left),
        right=tuple(right),
        condition=condition,
        successor=tuple(successor),
        probability=probability,
        line=place["line"],
        column=column0,
        text=body.strip(),
        key=key,
    )
    contexts = [(m.symbol, len(m.params), m.column) for m in left_mods + right_mods if m.symbol not in "[]*"]
    return prod, arities, contexts


def parse_word(text: str, *, constants: dict[str, float] | None = None, source: str = "<word>") -> list[Module]:
    """Parse a word such as ``"F(1)[+A(2*r,3)]B"``; parameters are constant expressions."""
    place = {"source": source, "line": 1}
    consts = constants or {}
    word = []
    for m in _scan_modules(text, 1, place):
        word.append(Module(m.symbol, tuple(float(_expression(t, c, place, constants=consts).value) for t, c in m.params)))
    return word


def _vector(value: str, col: int, place: dict, constants: dict, key: str) -> tuple[float, float, float]:
    parts = [p for p in re.split(r"[,\s]+", value.strip()) if p] if "," not in value else value.split(",")
    if len(parts) != 3:
        raise RuleError(
            f"{key} needs three numbers (x y z), got {value.strip()!r}", source=place["source"], line=place["line"], column=col
        )
    out = []
    offset = 0
    for p in parts:
        k = value.find(p, offset)
        offset = k + len(p)
        e = _expression(p, col + k, place, constants=constants)
        out.append(float(e.value))
    return tuple(out)


def parse_rules(text: str, *, source: str = "<rules>") -> LSystem:
    """Parse rule text (format: docs/rules.md) into an LSystem.

    Lines are read in order and the first error stops the parse: a rule is compiled as soon as its
    line is read (a rule using a constant defined further down is compiled at the end).

    Args:
        text: the rules.
        source: name used in error messages (the file name).

    Raises:
        RuleError: any syntax or semantic problem, as ``source:line:column: message``.
    """
    if not isinstance(text, str):
        raise TypeError(f"rule text must be a str, got {type(text).__name__}")
    constants: dict[str, float] = {}
    random_source = RandomSource()
    directives: dict[str, tuple[str, int, int]] = {}  # key -> (value, line, column of value)
    # per section: [raw item, compiled result or None (deferred: uses a constant defined later)]
    rules: dict[str, list[list]] = {s: [] for s in _SECTIONS}
    section = "productions"
    late_constant = False  # a #define after some rule was compiled: recompile all at the end

    def compile_item(item):
        raw, lineno, arrow, arrow_len = item
        place = {"source": source, "line": lineno}
        indent = len(raw) - len(raw.lstrip())
        return _parse_production(raw[indent:], indent + 1, place, constants, random_source, arrow - indent, arrow_len)

    def add_directive(key, value, lineno, vcol, col):
        if key in directives:
            raise RuleError(
                f"directive '{key}' given twice (first on line {directives[key][1]})",
                source=source,
                line=lineno,
                column=col,
            )
        directives[key] = (value, lineno, vcol)

    for lineno, raw in _iter_lines(text, source):
        stripped = raw.strip()
        if not stripped:
            continue
        indent = len(raw) - len(raw.lstrip())
        place = {"source": source, "line": lineno}
        if stripped[0] == "#":
            hm = _HASH_WORD_RE.match(stripped)
            if hm is None:
                after = stripped[1:2]
                if not after or after.isspace() or after == "#":
                    continue  # a comment line: '#' then a blank (or '##')
                raise RuleError(
                    f"a '#' line is a comment only when '#' is followed by a blank ('# note'); got {stripped[:16]!r}",
                    source=source,
                    line=lineno,
                    column=indent + 1,
                )
            word = hm.group(1)
            if word == "define":
                rest = stripped[len("#define") :]
                m = re.match(r"\s+([A-Za-z_][A-Za-z0-9_]*)\s+(.*)$", rest)
                if not m or not m.group(2).strip():
                    raise RuleError("expected '#define NAME expression'", source=source, line=lineno, column=indent + 1)
                name = m.group(1)
                if name in constants:
                    raise RuleError(f"constant {name!r} is defined twice", source=source, line=lineno, column=indent + 9)
                expr_col = indent + 1 + len("#define") + m.start(2)
                e = _expression(m.group(2), expr_col, place, constants=constants)
                if not e.is_constant:
                    raise RuleError("a #define needs a constant expression", source=source, line=lineno, column=expr_col)
                value = float(e.value)
                if not math.isfinite(value):
                    raise RuleError(f"constant {name!r} is not finite ({value:g})", source=source, line=lineno,
                                    column=expr_col)
                constants[name] = value
                if any(r[1] is not None for sec in rules.values() for r in sec):
                    late_constant = True
                continue
            if word.lower() in ("ignore", "consider"):
                key = word.lower()
                rest = stripped[hm.end() :]
                vcol = indent + 1 + hm.end()
                colon = rest.lstrip()
                if colon.startswith(":"):
                    vcol += len(rest) - len(colon) + 1
                    rest = colon[1:]
                add_directive(key, rest, lineno, vcol, indent + 1)
                continue
            raise RuleError(
                f"unknown directive '#{word}'; the '#' directives are #define, #ignore: and #consider: "
                f"(a comment line is '#' followed by a blank: '# note')",
                source=source,
                line=lineno,
                column=indent + 1,
            )
        dm = _DIRECTIVE_RE.match(raw)
        key = re.sub(r"\s+", " ", dm.group(1).lower()) if dm else None
        if dm and key in _DIRECTIVES:
            key = _DIRECTIVE_ALIASES.get(key, key)
            value = dm.group(2)
            vcol = dm.start(2) + 1
            if key in _SECTIONS:
                if value.strip():
                    raise RuleError(
                        f"section header '{key}:' takes no value; put rules on the following lines",
                        source=source,
                        line=lineno,
                        column=vcol + len(value) - len(value.lstrip()),
                    )
                section = key
                continue
            add_directive(key, value, lineno, vcol, indent + 1)
            continue
        arrow = raw.find("-->")
        arrow_len = 3
        if arrow < 0:
            arrow = raw.find("->")
            arrow_len = 2
        if arrow < 0:
            arrow = raw.find("\u2192")  # the book's arrow
            arrow_len = 1
        if arrow >= 0:
            item = (raw, lineno, arrow, arrow_len)
            try:
                result = compile_item(item)
            except RuleError as exc:
                if not exc.unknown_name:
                    raise
                result = None  # may use a constant defined further down
            rules[section].append([item, result])
            continue
        if dm and len(key) > 1:
            raise RuleError(
                f"unknown directive {dm.group(1).strip()!r}; known: {', '.join(sorted(_DIRECTIVES))}",
                source=source,
                line=lineno,
                column=indent + 1,
            )
        raise RuleError(
            "expected a rule 'predecessor -> successor' (no '->' found), a 'key: value' directive "
            "or '#define NAME value'",
            source=source,
            line=lineno,
            column=indent + 1,
        )

    def directive(key):
        return directives.get(key)

    def const_value(key, kind=float):
        d = directive(key)
        if d is None:
            return None
        value, lineno, vcol = d
        place = {"source": source, "line": lineno}
        if not value.strip():
            raise RuleError(f"directive '{key}' needs a value", source=source, line=lineno, column=vcol)
        e = _expression(value, vcol, place, constants=constants)
        v = float(e.value)
        if not math.isfinite(v):
            raise RuleError(f"'{key}' must be finite, got {value.strip()!r}", source=source, line=lineno, column=vcol)
        if kind is int:
            if v != int(v) or v < 0:
                raise RuleError(
                    f"'{key}' must be a whole number >= 0, got {value.strip()!r}", source=source, line=lineno, column=vcol
                )
            return int(v)
        return v

    # Rules
    compiled: dict[str, list[Production]] = {s: [] for s in _SECTIONS}
    produced: list[tuple[str, int, int, int, str]] = []  # (symbol, arity, line, column, section)
    context_modules: list[tuple[str, int, int, int]] = []  # (symbol, arity, line, column)
    for sec in ("productions", "decomposition", "homomorphism"):
        for item, result in rules[sec]:
            if result is None or late_constant:
                result = compile_item(item)
            prod, arities, contexts = result
            lineno = item[1]
            compiled[sec].append(prod)
            produced.extend((s, a, lineno, c, sec) for s, a, c in arities)
            context_modules.extend((s, a, lineno, c) for s, a, c in contexts)
    # Axiom
    axiom: list[Module] = []
    d = directive("axiom")
    if d is None:
        raise RuleError("missing 'axiom:' directive", source=source, line=0, column=0)
    value, lineno, vcol = d
    place = {"source": source, "line": lineno}
    raw_axiom = _scan_modules(value, vcol, place)
    if not raw_axiom:
        raise RuleError("the axiom is empty", source=source, line=lineno, column=vcol)
    for m in raw_axiom:
        params = []
        for t, c in m.params:
            v = float(_expression(t, c, place, constants=constants).value)
            if not math.isfinite(v):
                raise RuleError(f"axiom parameter {t.strip()!r} is not finite ({v:g})", source=source, line=lineno,
                                column=c)
            params.append(v)
        axiom.append(Module(m.symbol, tuple(params)))
        produced.append((m.symbol, len(m.params), lineno, m.column, "axiom"))
    _check_arities(compiled, produced, context_modules, source)
    # Ignore / consider
    ignore: frozenset[str] = frozenset()
    d = directive("ignore")
    if d is not None:
        ignore = frozenset(_symbol_list(d, source, "ignore"))
    d = directive("consider")
    if d is not None:
        if directive("ignore") is not None:
            raise RuleError("give either 'ignore:' or 'consider:', not both", source=source, line=d[1], column=d[2])
        consider = set(_symbol_list(d, source, "consider"))
        every = {s for s, _a, _l, _c, _w in produced} | {s for s, _a, _l, _c in context_modules}
        ignore = frozenset(every - consider - {"[", "]", "*"})
    turtle = _turtle_settings(directive, const_value, constants, source)
    derivation_length = const_value("derivation length", int)
    seed = const_value("seed", int)
    max_depth = const_value("maximum depth", int)
    if max_depth is not None and not 1 <= max_depth <= MAX_RECURSION_DEPTH:
        d = directive("maximum depth")
        raise RuleError(f"'maximum depth' must lie in 1..{MAX_RECURSION_DEPTH}, got {max_depth}", source=source,
                        line=d[1], column=d[2])
    name = directive("name")[0].strip() if directive("name") else ""
    description = directive("description")[0].strip() if directive("description") else ""
    return LSystem(
        axiom=axiom,
        productions=tuple(compiled["productions"]),
        decomposition=tuple(compiled["decomposition"]),
        homomorphism=tuple(compiled["homomorphism"]),
        ignore=ignore,
        constants=dict(constants),
        derivation_length=derivation_length or 0,
        seed=seed,
        turtle=turtle,
        name=name,
        description=description,
        source=source,
        random_source=random_source,
        max_depth=max_depth or MAX_RECURSION_DEPTH,
    )


def _symbol_list(d, source: str, key: str) -> list[str]:
    """The symbols of an ``ignore:``/``consider:`` value: each non-blank character (``@Ts`` as one)."""
    value, lineno, vcol = d
    out = []
    k = 0
    while k < len(value):
        ch = value[k]
        if ch.isspace():
            k += 1
            continue
        if ch in "[]()":
            raise RuleError(f"cannot {key} {ch!r}", source=source, line=lineno, column=vcol + k)
        name = _at_name(value, k)
        out.append(name)
        k += len(name)
    return out


def _check_arities(compiled, produced, context_modules, source: str) -> None:
    """A module that a rule table rewrites must have an arity some rule of it expects."""
    arity_of = {
        sec: {p.predecessor: {} for p in compiled[sec]} for sec in ("productions", "decomposition", "homomorphism")
    }
    for sec, table in arity_of.items():
        for p in compiled[sec]:
            table[p.predecessor].setdefault(len(p.params), p.line)
    for symbol, arity, lineno, col, where in sorted(produced, key=lambda r: (r[2], r[3])):
        tables = ("homomorphism",) if where == "homomorphism" else ("productions", "decomposition", "homomorphism")
        for sec in tables:
            expected = arity_of[sec].get(symbol)
            if expected is not None and arity not in expected:
                want = " or ".join(str(a) for a in sorted(expected))
                first_line = min(expected.values())
                raise RuleError(
                    f"wrong parameter count: module {symbol!r} has {arity} parameter(s) here, but the "
                    f"{_SECTION_RULE[sec]} for {symbol!r} (line {first_line}) expects {want}",
                    source=source,
                    line=lineno,
                    column=col,
                )
    # A context module must have a parameter count the word can hold, else its rule never applies.
    word_arities: dict[str, set[int]] = {}
    for symbol, arity, _l, _c, where in produced:
        if where != "homomorphism":
            word_arities.setdefault(symbol, set()).add(arity)
    for symbol, arity, lineno, col in context_modules:
        have = word_arities.get(symbol)
        if have is not None and arity not in have:
            raise RuleError(
                f"wrong parameter count: context module {symbol!r} has {arity} parameter(s), but the axiom "
                f"and rules only make {symbol!r} with {' or '.join(str(a) for a in sorted(have))}",
                source=source,
                line=lineno,
                column=col,
            )


def _turtle_settings(directive, const_value, constants, source: str) -> TurtleSettings:
    """TurtleSettings from the directives (degrees -> radians, y-up vectors -> the Z-up world)."""
    turtle_kw = {}
    for key, attr in (("step", "step"), ("width", "width"), ("pipe exponent", "pipe_exponent"),
                      ("tip radius", "tip_radius"), ("elasticity", "elasticity"), ("leaf size", "leaf_size"),
                      ("width increment", "width_increment"), ("color increment", "color_increment")):
        v = const_value(key)
        if v is not None:
            turtle_kw[attr] = v
    angle = const_value("angle")
    if angle is not None:
        turtle_kw["angle"] = math.radians(angle)

    def choice(key, valid, attr, convert):
        d = directive(key)
        if d is None:
            return
        value, lineno, vcol = d
        word = re.sub(r"[\s_-]+", " ", value.strip().lower())
        if word not in valid:
            raise RuleError(
                f"{key} must be one of {', '.join(valid)}, got {value.strip()!r}",
                source=source,
                line=lineno,
                column=vcol + len(value) - len(value.lstrip()),
            )
        turtle_kw[attr] = convert(word)

    choice("width mode", [m.value for m in WidthMode], "width_mode", WidthMode)
    choice("tropism mode", [m.value for m in TropismMode], "tropism_mode", TropismMode)
    choice("leaf shape", [s.value for s in LeafShape], "leaf_shape", LeafShape)
    choice("up axis", ["z", "y"], "up_axis", str)
    up = turtle_kw.get("up_axis", "z")
    for key in ("tropism", "heading", "left"):
        d = directive(key)
        if d is not None:
            value, lineno, vcol = d
            x, y, z = _vector(value, vcol, {"source": source, "line": lineno}, constants, key)
            turtle_kw[key] = (x, -z, y) if up == "y" else (x, y, z)
    try:
        return TurtleSettings(**turtle_kw)
    except ValueError as exc:
        # Name the directive that carries the bad value.
        lineno, vcol = 0, 0
        for key in ("step", "width increment", "width", "pipe exponent", "tip radius", "elasticity", "angle",
                    "heading", "left", "leaf size", "color increment", "tropism"):
            attr = key.replace(" ", "_")
            if attr in str(exc) and directive(key) is not None:
                _v, lineno, vcol = directive(key)
                break
        raise RuleError(f"bad turtle setting: {exc}", source=source, line=lineno, column=vcol) from None


#: a rule file larger than this is refused before it is read (``load_rules(max_bytes=...)``).
MAX_RULE_FILE_BYTES = 8 * 2**20


def load_rules(path: str | Path, *, max_bytes: int | None = MAX_RULE_FILE_BYTES) -> LSystem:
    """Read and parse a rule file; the suffix picks the reader.

    ``.lpy``: the declarative subset of L-Py (``growth.lpy``, no Python is run); ``.l``: cpfg's
    L-system files (``growth.cpfg``); anything else: treesway's ``.rules`` format.

    Args:
        path: the file.
        max_bytes: refuse larger files (None: no limit).

    Raises:
        FileNotFoundError: naming the file when it does not exist.
        RuleError: as ``parse_rules``, with the file name as source; also a file over ``max_bytes``
            or one that is not UTF-8 text (naming the line and column of the first bad byte).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"rule file not found: {str(p)!r}")
    size = p.stat().st_size
    if max_bytes is not None and size > max_bytes:
        raise RuleError(
            f"rule file is {size / 2**20:.1f} MiB, over the {max_bytes / 2**20:.1f} MiB limit of rule files "
            f"(load_rules(max_bytes=...) raises it)",
            source=str(p),
            line=0,
            column=0,
        )
    data = p.read_bytes()
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        start = exc.start
        line = data.count(b"\n", 0, start) + 1
        col = start - (data.rfind(b"\n", 0, start) + 1) + 1
        raise RuleError(
            f"the file is not UTF-8 text: byte 0x{data[start]:02x} cannot be decoded (save it as UTF-8)",
            source=str(p),
            line=line,
            column=col,
        ) from None
    suffix = p.suffix.lower()
    if suffix == ".lpy":
        from growth.lpy import parse_lpy

        return parse_lpy(text, source=str(p))
    if suffix == ".l":
        from growth.cpfg import parse_cpfg

        return parse_cpfg(text, source=str(p))
    return parse_rules(text, source=str(p))


# --------------------------------------------------------------------------------------------------
# Where a module of a derived word came from (for error messages; slow, used only after a failure)


def _step_origins(ls: LSystem, table: _Table, word: list, origins: list, what: str):
    """One rewriting step like ``_rewrite_step`` (same rule choice, same random draws), also
    carrying each module's origin ``(what, line, column)``; returns (word, origins, applied)."""
    rs = ls.random_source
    match = _bracket_match(word) if table.contextual else None
    out: list = []
    out_origin: list = []
    applied = False
    for i, m in enumerate(word):
        groups = table.index.get(m[0])
        chosen = None
        if groups is not None:
            params = m[1]
            for g in groups:
                if g.arity != len(params):
                    continue
                env = _bind_context(g, word, i, match, ls.ignore) if g.contextual else params
                if env is None or (g.condition is not None and not g.condition(env)):
                    continue
                alts = g.alternatives
                chosen = alts[0] if len(alts) == 1 else alts[bisect.bisect_right(g.cumulative, rs.random())]
                break
        if chosen is None:
            out.append(m)
            out_origin.append(origins[i])
            continue
        applied = True
        for item in chosen.successor:
            if item.constant is not None:
                out.append(item.constant)
            else:
                out.append(Module(item.symbol, tuple(e.evaluate(env) for e in item.params)))
            out_origin.append((what, chosen.line, item.column))
    return out, out_origin, applied


def _cut_origins(word: list, origins: list):
    keep = _cut_kept(word)
    return [word[k] for k in keep], [origins[k] for k in keep]


def module_origin(
    lsystem: LSystem,
    index: int,
    *,
    steps: int | None = None,
    rng: np.random.Generator | int | None = None,
    homomorphism: bool = True,
) -> tuple[str, int, int]:
    """Which rule wrote module ``index`` of the derived (and homomorphism-applied) word.

    The derivation is repeated with the same steps and seed (rewriting is deterministic for a
    given seed), carrying each module's origin; this is slow and meant for error messages.

    Returns:
        ``(what, line, column)``: ``what`` is ``"axiom"``, ``"production"``, ``"decomposition"`` or
        ``"homomorphism"``; line and column of the successor module in the rule text (the
        ``axiom:`` line's column 0 for the axiom).
    """
    if steps is None:
        steps = lsystem.derivation_length
    lsystem.random_source.reset(_as_generator(rng, lsystem.seed))
    word = list(lsystem.axiom)
    origins = [("axiom", 0, 0)] * len(word)

    def recursive(table, word, origins, what):
        for _ in range(lsystem.max_depth + 1):
            word, origins, applied = _step_origins(lsystem, table, word, origins, what)
            if not applied:
                break
        return word, origins

    decomp = lsystem._decomposition_table
    if decomp.index:
        word, origins = recursive(decomp, word, origins, "decomposition")
    word, origins = _cut_origins(word, origins)
    for _step in range(int(steps)):
        before = word
        if lsystem._production_table.index:
            word, origins, _a = _step_origins(lsystem, lsystem._production_table, word, origins, "production")
        if decomp.index:
            word, origins = recursive(decomp, word, origins, "decomposition")
        word, origins = _cut_origins(word, origins)
        if word == before and not lsystem.is_stochastic:
            break
    if homomorphism and lsystem._homomorphism_table.index:
        lsystem.random_source.reset(_as_generator(rng, lsystem.seed))
        word, origins = recursive(lsystem._homomorphism_table, word, origins, "homomorphism")
    if not 0 <= index < len(word):
        return ("word", 0, 0)
    return origins[index]
