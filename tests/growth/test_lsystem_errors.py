"""Malformed rule files: every error is a RuleError naming the problem and its line:column."""

import pytest

from growth.lsystem import RuleError, derive, parse_rules


def error_of(text, source="bad.rules"):
    with pytest.raises(RuleError) as info:
        parse_rules(text, source=source)
    return info.value


@pytest.mark.parametrize(
    "text, message, line, column",
    [
        # unbalanced brackets
        ("axiom: F[+F\nF -> F", "'\\[' is never closed", 1, 9),
        ("axiom: F\nF -> F[+F]]F", "'\\]' without a matching '\\['", 2, 11),
        ("axiom: F\nF -> F[+F[-F]", "'\\[' is never closed", 2, 7),
        # unknown identifiers in conditions and successors
        ("axiom: A(1)\nA(x) : y > 1 -> B", "unknown identifier 'y'; known here: x", 2, 8),
        ("axiom: A(1)\nA(x) -> B(x*k)", "unknown identifier 'k'", 2, 13),
        ("axiom: A(1)\nA(x) : x > 1 and foo(x) -> B", "unknown function 'foo'", 2, 18),
        # division by zero found while parsing
        ("axiom: A(1)\nA(x) -> A(x/0)", "division by zero", 2, 12),
        ("#define k 1/0\naxiom: A", "division by zero", 1, 12),
        # probabilities
        ("axiom: A\nA -> (0.3) B\nA -> (0.6) C", "sum to 0.9, not 1", 2, 1),
        ("axiom: A\nA -> (0.3) B\nA -> C", "no probability", 3, 1),
        ("axiom: A\nA -> (1.5) B", "probability must lie in \\[0, 1\\]", 2, 7),
        ("axiom: A(1)\nA(x) -> (x) B", "constant expression", 2, 10),
        ("axiom: A\nA -> B\nA -> C", "no probability", 3, 1),
        # bad directive values
        ("angle: abc\naxiom: A", "unknown identifier 'abc'", 1, 8),
        ("angle:\naxiom: A", "needs a value", 1, 7),
        ("step: -1\naxiom: A", "step must be a positive length", 1, 6),
        ("width mode: foo\naxiom: A", "width mode must be one of explicit, pipe", 1, 13),
        ("derivation length: 2.5\naxiom: A", "whole number", 1, 19),
        ("seed: -3\naxiom: A", "whole number", 1, 6),
        ("tropism: 0 1\naxiom: A", "three numbers", 1, 9),
        ("elasticity: -1\naxiom: A", "elasticity must be >= 0", 1, 12),
        ("foo: 1\naxiom: A", "unknown directive 'foo'", 1, 1),
        ("axiom: A\naxiom: B", "given twice", 2, 1),
        ("ignore: [\naxiom: A", "cannot ignore", 1, 9),
        ("#define x\naxiom: A", "expected '#define NAME expression'", 1, 1),
        # structure
        ("angle: 20", "missing 'axiom:'", 0, 0),
        ("axiom: A\nA B -> C", "exactly one module", 2, 3),
        ("axiom: A\nF", "expected a rule", 2, 1),
        ("axiom: A(1)\nA : x > 1", "no '->' found", 2, 1),
        ("axiom: A\nA[B] < C -> D", "not allowed in a left context", 2, 2),
        ("axiom: A(1)\nA(2) -> B", "must be a name", 2, 3),
        ("axiom: A(1,2)\nA(x,x) -> B", "bound twice", 2, 5),
        ("axiom: A\nA -> B\n/* never closed", "never closed", 3, 1),
        ("axiom: A\nA -> F(1", "unclosed '\\('", 2, 7),
        ("axiom: A\nproductions: A -> B", "takes no value", 2, 14),
        ("axiom: A\ndecomposition:\nA < B -> C", "context-free", 3, 1),
        # wrong parameter count
        ("axiom: A(1,2)\nA(x) -> B", "module 'A' has 2 parameter\\(s\\) here, but the production for 'A' \\(line 2\\) expects 1", 1, 8),
        ("axiom: A(1)\nA(x) -> A(x,1)", "has 2 parameter", 2, 9),
        ("axiom: A(1)B\nA(x,y) < B -> C", "context module 'A' has 2 parameter", 2, 1),
        ("axiom: BA(1)\nB > A -> C", "context module 'A' has 0 parameter", 2, 5),
        ("axiom: A(1)\nA(x) -> A(x)\nhomomorphism:\nA(x,y) -> F", "homomorphism rule for 'A'", 1, 8),
    ],
)
def test_malformed_rule_files(text, message, line, column):
    err = error_of(text)
    assert err.source == "bad.rules"
    assert (err.line, err.column) == (line, column), str(err)
    assert str(err).startswith(f"bad.rules:{line}:{column}: ")
    import re

    assert re.search(message, err.message), err.message


def test_columns_survive_comments():
    err = error_of("/* a comment */ axiom: F[")
    assert (err.line, err.column) == (1, 25)
    err = error_of("/* line 1\n   line 2 */\n# note\naxiom: A\nA -> B(q)")
    assert (err.line, err.column) == (5, 8)


def test_division_by_zero_during_derivation_names_rule_and_step():
    ls = parse_rules("axiom: A(3)\nA(x) : x > 0.5 -> A(x-1)\nA(x) -> B(1/x)", source="div.rules")
    # A(3) -> A(2) -> A(1) -> A(0); at step 4 the second rule divides by zero.
    assert derive(ls, steps=3)[0].params == (0.0,)
    with pytest.raises(RuleError) as info:
        derive(ls, steps=5)
    err = info.value
    assert (err.line, err.column) == (3, 1)
    assert "division by zero" in err.message and "step 4" in err.message and "A(0)" in err.message
    assert str(err).startswith("div.rules:3:1: ")


def test_math_domain_error_during_derivation():
    ls = parse_rules("axiom: A(1)\nA(x) -> A(x-2)F(sqrt(x))")
    with pytest.raises(RuleError, match="step 2") as info:
        derive(ls, steps=2)
    assert info.value.line == 2


def test_runaway_growth_message():
    ls = parse_rules("axiom: F\nF -> F[+F]F[-F]F", source="run.rules")
    with pytest.raises(RuleError, match="runaway growth: at derivation step 5 .* over the limit max_modules=5000") as info:
        derive(ls, steps=50, max_modules=5000)
    assert info.value.line == 2
