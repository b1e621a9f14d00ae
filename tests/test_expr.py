"""Tests for launchopt.expr, the safe expression language."""

import math
import os
import random

import casadi as ca
import pytest

from launchopt.expr import Expression, ExpressionError, parse, parse_comparison


def value(text, **env):
    return parse(text).evaluate(env)


def sx_value(text, **env):
    """Evaluate ``text`` through to_sx with SX symbols substituted by ``env``."""
    symbols = {name: ca.SX.sym(name) for name in env}
    expr = parse(text).to_sx(symbols)
    f = ca.Function("f", list(symbols.values()), [expr])
    return float(f(*env.values()))


# ---------------------------------------------------------------- grammar
@pytest.mark.parametrize("text, expected", [
    ("-2**2", -4.0),
    ("2**3**2", 512.0),
    ("2^3^2", 512.0),
    ("2*3^2", 18.0),
    ("2*3**2", 18.0),
    ("(-2)**2", 4.0),
    ("2**-1", 0.5),
    ("-2^-2", -0.25),
    ("1 - 2 - 3", -4.0),
    ("12 / 3 / 2", 2.0),
    ("2 + 3 * 4", 14.0),
    ("(2 + 3) * 4", 20.0),
    ("--3", 3.0),
    ("+-+3", -3.0),
    ("2.5E+3", 2500.0),
    (".5", 0.5),
    ("1e-6", 1e-6),
    ("3.", 3.0),
    ("  \t1 +\n 2  ", 3.0),
])
def test_precedence_and_numbers(text, expected):
    assert value(text) == pytest.approx(expected, rel=1e-15)


def test_unary_minus_binds_looser_than_power():
    assert value("-x^2", x=3.0) == -9.0
    assert value("-x**2", x=3.0) == -9.0


@pytest.mark.parametrize("text, expected", [
    ("pi/2 - 2", math.pi / 2 - 2),
    ("atan2(1, -1)", 3 * math.pi / 4),
    ("sqrt(2)**2", 2.0),
    ("sin(pi/6) + cos(0) + tan(0)", 1.5),
    ("asin(1) + acos(1) + atan(1)", math.pi / 2 + math.pi / 4),
    ("sinh(0) + cosh(0) + tanh(0)", 1.0),
    ("exp(log(3))", 3.0),
    ("abs(-4) + min(1, 2) + max(1, 2)", 7.0),
])
def test_evaluate_known_values(text, expected):
    assert value(text) == pytest.approx(expected, rel=1e-14)


def test_evaluate_with_names():
    assert value("K*m1/(m1+m2)", K=10, m1=1, m2=4) == pytest.approx(2.0)
    assert value("J1**2 + J2**2", J1=3, J2=4) == 25.0
    assert isinstance(value("1"), float)


def test_names_and_constants():
    assert parse("h*sin(w) + pi").names == frozenset({"h", "w"})
    assert parse("max(a, b) - a").names == frozenset({"a", "b"})
    assert parse("2*pi").is_constant
    assert not parse("x").is_constant


def test_pi_cannot_be_shadowed():
    assert value("pi", pi=3.0) == math.pi
    assert float(parse("pi").to_sx({"pi": 3.0})) == pytest.approx(math.pi)


def test_parse_numbers():
    assert parse(3).evaluate({}) == 3.0
    assert parse(3).text == "3"
    assert parse(2.5).evaluate({}) == 2.5
    assert parse(2.5).is_constant
    assert float(parse(-1.5).to_sx({})) == -1.5


@pytest.mark.parametrize("bad, type_name", [(True, "bool"), (None, "NoneType"), ([1], "list")])
def test_parse_rejects_non_numbers(bad, type_name):
    with pytest.raises(ExpressionError, match=f"expected a number or an expression string, got {type_name}"):
        parse(bad)


def test_expression_equality_ignores_tree_identity():
    assert parse("a + b") == parse("a + b")
    assert isinstance(parse("a"), Expression)


# ---------------------------------------------------------------- casadi
def test_to_sx_is_sx_with_correct_derivative():
    x = ca.SX.sym("x")
    expr = parse("x**3 + sin(x)").to_sx({"x": x})
    assert isinstance(expr, ca.SX)
    jac = ca.Function("j", [x], [ca.jacobian(expr, x)])
    assert float(jac(0.7)) == pytest.approx(3 * 0.49 + math.cos(0.7), rel=1e-14)


def test_to_sx_constant_and_float_env():
    assert isinstance(parse("2*pi").to_sx({}), ca.SX)
    assert float(parse("a*b").to_sx({"a": 2.0, "b": ca.DM(3)})) == 6.0


def test_to_sx_with_mx():
    m = ca.MX.sym("m")
    expr = parse("min(m, 1) + atan2(m, 2)^2").to_sx({"m": m})
    assert isinstance(expr, ca.MX)
    f = ca.Function("f", [m], [expr])
    assert float(f(0.5)) == pytest.approx(0.5 + math.atan2(0.5, 2) ** 2)


AGREEMENT_CASES = [
    "a + b*c - a/b",
    "-a^2 + b**3**0.5",
    "sin(a)*cos(b) + tan(c/10)",
    "exp(a/4) - log(b) + sqrt(c)",
    "atan2(a, -b) + abs(a - c)",
    "min(a, b) * max(b, c) / (1 + c)",
    "sinh(a/3) + cosh(b/3) - tanh(c)",
    "asin(a/4) + acos(-b/4) + atan(c)",
    "pi*a^2 - 2*pi*b*c",
]


@pytest.mark.parametrize("text", AGREEMENT_CASES)
def test_to_sx_and_evaluate_agree(text):
    rng = random.Random(text)
    for _ in range(5):
        env = {name: rng.uniform(0.1, 3.9) for name in ("a", "b", "c")}
        assert sx_value(text, **env) == pytest.approx(value(text, **env), rel=1e-12)


def test_to_sx_and_evaluate_agree_on_random_trees():
    rng = random.Random(1234)

    def gen(depth):
        if depth == 0 or rng.random() < 0.25:
            return rng.choice(["x", "y", str(rng.randint(1, 5)), "pi", "0.5"])
        kind = rng.choice(["bin", "bin", "neg", "fn", "fn2"])
        if kind == "bin":
            return f"({gen(depth - 1)} {rng.choice(['+', '-', '*'])} {gen(depth - 1)})"
        if kind == "neg":
            return f"-{gen(depth - 1)}"
        if kind == "fn":
            return f"{rng.choice(['sin', 'cos', 'atan', 'tanh'])}({gen(depth - 1)})"
        return f"{rng.choice(['min', 'max', 'atan2'])}({gen(depth - 1)}, {gen(depth - 1)})"

    for _ in range(30):
        text = gen(4)
        x, y = rng.uniform(-2, 2), rng.uniform(-2, 2)
        assert sx_value(text, x=x, y=y) == pytest.approx(value(text, x=x, y=y), rel=1e-12, abs=1e-12)


# ---------------------------------------------------------------- errors
def assert_one_line_error(text, *fragments):
    with pytest.raises(ExpressionError) as info:
        parse(text)
    message = str(info.value)
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, message
    return info.value


@pytest.mark.parametrize("text, fragment, column", [
    ("a.b", "attribute access is not allowed", 1),
    ("sin(x).real", "attribute access is not allowed", 6),
    ("x[0]", "indexing", 1),
    ("'abc'", "string literals are not allowed", 0),
    ('x + "1"', "string literals are not allowed", 4),
    ("lambda x: x", "keyword 'lambda' is not allowed", 0),
    ("1; 2", "unexpected ';'", 1),
    ("a = 1", "'=' is not allowed", 2),
    ("1 +", "unexpected end of expression", 3),
    ("(1", "expected ')'", 2),
    ("1)", "unexpected ')'", 1),
    ("1 2", "unexpected number '2'", 2),
    ("a b", "unexpected name 'b'", 2),
    ("", "empty expression", 0),
    ("   ", "empty expression", 3),
    ("**2", "unexpected '**'", 0),
    ("a +* b", "unexpected '*'", 3),
    ("2 ** * 3", "unexpected '*'", 5),
    ("sin", "function 'sin' must be called", 0),
    ("atan2(1)", "atan2() takes 2 arguments, got 1", 0),
    ("sin(1, 2)", "sin() takes 1 argument, got 2", 0),
    ("max(1, 2, 3)", "max() takes 2 arguments, got 3", 0),
    ("min(1, )", "unexpected ')'", 7),
    ("a == b", "comparison '==' is not allowed", 2),
    ("a < b", "comparison '<' is not allowed", 2),
    ("2 $ 3", "unexpected '$'", 2),
    ("__x + 1", "names starting with '__' are not allowed", 0),
])
def test_syntax_errors(text, fragment, column):
    err = assert_one_line_error(text, fragment, repr(text), f"at column {column}")
    assert err.position == column
    assert err.text == text


def test_error_message_format():
    assert_one_line_error("a +* b", "malformed expression 'a +* b' at column 3: unexpected '*'")


def test_error_is_value_error():
    with pytest.raises(ValueError):
        parse("1 +")


def test_dunder_import_is_rejected_and_never_executed(tmp_path):
    target = tmp_path / "pwned"
    text = f"__import__('os').system('touch {target}')"
    assert_one_line_error(text, "names starting with '__' are not allowed")
    assert_one_line_error("__import__('os').system('touch /tmp/pwned')", "'__'")
    assert not target.exists()
    assert not os.path.exists("/tmp/pwned")


def test_unknown_function_with_suggestion():
    err = assert_one_line_error("son(x)", "unknown function 'son' in 'son(x)'", "allowed: ", "did you mean 'sin'")
    assert err.position == 0
    assert_one_line_error("foo(1)", "unknown function 'foo' in 'foo(1)'; allowed: abs, acos")
    assert_one_line_error("x(1)", "unknown function 'x'")


def test_multiline_text_gives_one_line_error():
    assert_one_line_error("1 +\n* 2", "unexpected '*'")


@pytest.mark.parametrize("method", ["evaluate", "to_sx"])
def test_unknown_name(method):
    expr = parse("x + 1")
    with pytest.raises(ExpressionError) as info:
        getattr(expr, method)({"a": 1.0, "b": 2.0})
    assert str(info.value) == "unknown name 'x' in 'x + 1'; known names: a, b"
    with pytest.raises(ExpressionError, match="did you mean 'mass'"):
        getattr(parse("2*mas"), method)({"mass": 1.0, "t": 2.0})
    with pytest.raises(ExpressionError, match=r"known names: \(none\)"):
        getattr(expr, method)({})


@pytest.mark.parametrize("text, fragment", [
    ("log(-1)", "log(-1)"),
    ("log(0)", "log(0)"),
    ("1/0", "division by zero"),
    ("1/(x - 1)", "1 / 0"),
    ("sqrt(-4)", "sqrt(-4)"),
    ("asin(2)", "asin(2)"),
    ("exp(1000)", "exp(1000)"),
    ("(-8)**(1/3)", "math error"),
    ("0**-1", "math error"),
])
def test_evaluate_math_errors(text, fragment):
    with pytest.raises(ExpressionError) as info:
        parse(text).evaluate({"x": 1.0})
    message = str(info.value)
    assert "\n" not in message
    assert f"cannot evaluate {text!r}" in message and fragment in message


def test_evaluate_rejects_symbolic_values():
    with pytest.raises(ExpressionError, match="must be a number"):
        parse("x + 1").evaluate({"x": ca.SX.sym("x")})
    assert parse("x + 1").evaluate({"x": ca.DM(2)}) == 3.0


def test_to_sx_rejects_bad_values():
    with pytest.raises(ExpressionError, match="must be a number or a casadi expression"):
        parse("x + 1").to_sx({"x": "abc"})


# ---------------------------------------------------------------- comparisons
def test_parse_comparison_basic():
    assert parse_comparison("range == target") == (parse("range"), "==", parse("target"))
    left, op, right = parse_comparison("range == target")
    assert (left.text, op, right.text) == ("range", "==", "target")


@pytest.mark.parametrize("text, op, lhs, rhs", [
    ("h <= 2*h0 + 1", "<=", 1.0, 5.0),
    ("(a + b) >= max(a, b)", ">=", 3.0, 2.0),
    ("a^2>=-b", ">=", 1.0, -2.0),
])
def test_parse_comparison_operators(text, op, lhs, rhs):
    left, got_op, right = parse_comparison(text)
    env = {"h": 1.0, "h0": 2.0, "a": 1.0, "b": 2.0}
    assert got_op == op
    assert left.evaluate(env) == lhs and right.evaluate(env) == rhs


@pytest.mark.parametrize("text, fragment", [
    ("a + b", "found 0"),
    ("a == b == c", "found 2"),
    ("a <= b >= c", "found 2"),
    ("a < b", "operator '<' is not allowed"),
    ("a > b", "operator '>' is not allowed"),
    ("a = b", "operator '=' is not allowed"),
    ("a != b", "operator '!=' is not allowed"),
    ("== b", "missing left-hand side"),
    ("a ==", "missing right-hand side"),
    ("a == (b", "expected ')'"),
    ("a == b +", "unexpected end"),
    ("(a == b)", "found 0"),
])
def test_parse_comparison_errors(text, fragment):
    with pytest.raises(ExpressionError) as info:
        parse_comparison(text)
    message = str(info.value)
    assert "\n" not in message and fragment in message and repr(text) in message
    if "found" in fragment or "not allowed" in fragment:
        assert "'==', '<=', '>='" in message
