"""The safe expression parser: values, precedence, names, errors; never eval."""

import math

import numpy as np
import pytest

from growth.lsystem_expr import ExpressionError, RandomSource, compile_expression


def value(text, **kw):
    e = compile_expression(text, **kw)
    return e.evaluate(())


@pytest.mark.parametrize(
    "text, expected",
    [
        ("1 + 2 * 3", 7),
        ("(1 + 2) * 3", 9),
        ("2 ^ 3 ^ 2", 512),  # right-associative
        ("-2 ^ 2", -4),
        ("2 ** 3", 8),
        ("10 / 4", 2.5),
        ("1e-3 * 1000", 1.0),
        (".5 + .25", 0.75),
        ("--3", 3),
        ("3 > 2 and 2 > 1", 1.0),
        ("3 > 2 and not 2 > 1", 0.0),
        ("0 or 1 < 0", 0.0),
        ("1 == 1 && 2 != 3", 1.0),
        ("1 <= 1 || 0", 1.0),
        ("sqrt(16) + abs(-2)", 6),
        ("sin(30)", 0.5),  # degrees
        ("cos(60)", 0.5),
        ("tan(45)", 1.0),
        ("atan2(1, 1)", 45.0),
        ("asin(1)", 90.0),
        ("exp(log(5))", 5.0),
        ("min(3, 1, 2) + max(4, 5)", 6),
        ("floor(2.7) + ceil(2.1)", 5),
        ("sign(-3)", -1),
    ],
)
def test_values(text, expected):
    assert value(text) == pytest.approx(expected)


@pytest.mark.parametrize(
    "text, expected",
    [
        # every operand shape of the specialised arithmetic: parameter/constant/sub-expression
        ("x - 1", lambda x, y: x - 1),
        ("1 - x", lambda x, y: 1 - x),
        ("x - y", lambda x, y: x - y),
        ("x / 4", lambda x, y: x / 4),
        ("4 / y", lambda x, y: 4 / y),
        ("x / y", lambda x, y: x / y),
        ("2 * x - y / 4", lambda x, y: 2 * x - y / 4),
        ("(x + 1) / (y - 1)", lambda x, y: (x + 1) / (y - 1)),
        ("3 - (x * y)", lambda x, y: 3 - x * y),
        ("(x * y) + 3", lambda x, y: x * y + 3),
        ("x * y * x", lambda x, y: x * y * x),
        ("x ^ 2 + y", lambda x, y: x**2 + y),
        ("-x + y", lambda x, y: -x + y),
    ],
)
def test_parameter_arithmetic(text, expected):
    e = compile_expression(text, names={"x": 0, "y": 1})
    for x, y in ((3.0, 5.0), (-1.5, 2.25), (0.0, 7.0)):
        assert e.evaluate((x, y)) == pytest.approx(expected(x, y))


def test_logic_gives_floats():
    e = compile_expression("x > 1", names={"x": 0})
    assert type(e.evaluate((2.0,))) is float and e.evaluate((2.0,)) == 1.0
    assert type(e.evaluate((0.0,))) is float and e.evaluate((0.0,)) == 0.0
    assert type(value("not 0")) is float


def test_parameters_and_constants():
    e = compile_expression("l * r1 + w", names={"l": 0, "w": 1}, constants={"r1": 0.5})
    assert not e.is_constant
    assert e.evaluate((2.0, 3.0)) == pytest.approx(4.0)
    assert e.evaluate((4.0, 0.0)) == pytest.approx(2.0)
    c = compile_expression("r1 * 4", constants={"r1": 0.5})
    assert c.is_constant and c.value == 2.0


@pytest.mark.parametrize(
    "text, message, offset",
    [
        ("1 + y", "unknown identifier 'y'", 4),
        ("foo(1)", "unknown function 'foo'", 0),
        ("1 +", "ends too early", 3),
        ("(1 + 2", "expected '\\)'", 6),
        ("1 2", "unexpected '2'", 2),
        ("1 / 0", "division by zero", 2),
        ("x / 0", "division by zero", 2),
        ("sqrt(1, 2)", "takes 1 argument", 0),
        ("1 < 2 < 3", "chained comparison", 6),
        ("2 $ 3", r"unexpected character '\$'", 2),
        ("__import__('os')", "unexpected character", 11),
        ("__import__(1)", "unknown function '__import__'", 0),
        ("sqrt(-1)", r"sqrt\(\)", 0),
        ("sin", "needs arguments", 0),
    ],
)
def test_errors_name_the_place(text, message, offset):
    with pytest.raises(ExpressionError, match=message) as info:
        compile_expression(text, names={"x": 0})
    assert info.value.offset == offset


def test_runtime_errors_propagate():
    e = compile_expression("1 / x", names={"x": 0})
    assert e.evaluate((2.0,)) == 0.5
    with pytest.raises(ZeroDivisionError):
        e.evaluate((0.0,))
    with pytest.raises(ValueError):
        compile_expression("log(x)", names={"x": 0}).evaluate((0.0,))


def test_random_functions_are_seeded():
    src = RandomSource()
    e = compile_expression("ran(2)", random_source=src)
    assert not e.is_constant
    src.reset(np.random.default_rng(5))
    first = [e.evaluate(()) for _ in range(100)]
    src.reset(np.random.default_rng(5))
    again = [e.evaluate(()) for _ in range(100)]
    assert first == again
    assert all(0 <= v < 2 for v in first)
    n = compile_expression("nran(10, 2)", random_source=src)
    src.reset(np.random.default_rng(1))
    sample = np.array([n.evaluate(()) for _ in range(4000)])
    assert abs(sample.mean() - 10) < 0.15 and abs(sample.std() - 2) < 0.15
    with pytest.raises(ExpressionError, match="not allowed"):
        compile_expression("ran(1)")


def test_no_eval_of_python():
    # Python syntax that is not ours must be rejected, not executed.
    for text in ("[1, 2]", "lambda: 1", "1 if 1 else 2", "'a'", "x.y"):
        with pytest.raises(ExpressionError):
            compile_expression(text, names={"x": 0})
    assert math.isfinite(value("1"))
