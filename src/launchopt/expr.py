"""A small, safe expression language for numbers and formulas in problem files.

Expressions such as ``"pi/2 - 2"``, ``"K*m1/(m1+m2)"`` or ``"h*sin(w)"`` are
tokenized and parsed by a hand-written recursive-descent parser (no ``eval``,
``exec``, ``compile`` or ``ast``) into a private tree. One tree-walker, driven
by an operations table, builds either CasADi expressions or plain floats.

Grammar (precedence as in Python, ``^`` is an alias of ``**``)::

    sum     := product (('+' | '-') product)*
    product := unary (('*' | '/') unary)*
    unary   := ('+' | '-') unary | power
    power   := atom (('**' | '^') unary)?
    atom    := number | name | function '(' args ')' | '(' sum ')'
             | 'if' '(' sum compare sum ',' sum ',' sum ')'
    compare := '<' | '<=' | '>' | '>=' | '==' | '!='

``if(a < b, x, y)`` is ``x`` where the comparison holds and ``y`` elsewhere; as a float only
the chosen branch is evaluated (``if(l2 > h, asin(h/l2), 1)`` is defined for every ``l2``),
and in CasADi it is ``if_else`` (a value of the untaken branch never leaks into the result).

The constant ``pi`` is always ``math.pi``: a ``'pi'`` key in an environment is
ignored, and ``pi`` never appears in :attr:`Expression.names`.
"""

from __future__ import annotations

import difflib
import keyword
import math
import numbers
import operator
import re
from dataclasses import dataclass, field
from typing import Callable, Mapping, NamedTuple, NoReturn

import casadi as ca

from .correlations import clift_grace_weber, clift_grace_weber_sx

__all__ = ["ExpressionError", "Expression", "RESERVED_NAMES", "parse", "parse_comparison"]

#: Longest expression text accepted.
MAX_LENGTH = 2_000


class ExpressionError(ValueError):
    """Raised for malformed expressions or unknown names; ``str(err)`` is one line.

    Attributes
    ----------
    text : str or None
        The expression source.
    position : int or None
        0-based column of the problem in ``text``, when known.
    """

    def __init__(self, message: str, text: str | None = None, position: int | None = None):
        super().__init__(" ".join(message.splitlines()))
        self.text = text
        self.position = position


# name: (arity, float implementation, casadi implementation)
_FUNCTIONS: dict[str, tuple[int, Callable, Callable]] = {
    "sin": (1, math.sin, ca.sin), "cos": (1, math.cos, ca.cos), "tan": (1, math.tan, ca.tan),
    "asin": (1, math.asin, ca.asin), "acos": (1, math.acos, ca.acos),
    "atan": (1, math.atan, ca.atan), "sinh": (1, math.sinh, ca.sinh),
    "cosh": (1, math.cosh, ca.cosh), "tanh": (1, math.tanh, ca.tanh),
    "exp": (1, math.exp, ca.exp), "log": (1, math.log, ca.log),
    "sqrt": (1, math.sqrt, ca.sqrt), "abs": (1, abs, ca.fabs),
    "atan2": (2, math.atan2, ca.atan2), "min": (2, min, ca.fmin), "max": (2, max, ca.fmax),
    "log10": (1, math.log10, ca.log10),
    "step": (1, lambda x: 1.0 if x >= 0 else 0.0, lambda x: ca.if_else(x >= 0, 1, 0)),
    "clift_grace_weber": (1, clift_grace_weber, clift_grace_weber_sx),
}
# comparison inside if(): (float implementation, casadi implementation)
_CONDITIONS: dict[str, tuple[Callable, Callable]] = {
    "<": (operator.lt, operator.lt), "<=": (operator.le, operator.le), ">": (operator.gt, operator.gt),
    ">=": (operator.ge, operator.ge), "==": (operator.eq, operator.eq), "!=": (operator.ne, operator.ne),
}
_ARITHMETIC = {"+": operator.add, "-": operator.sub, "*": operator.mul,
               "/": operator.truediv, "neg": operator.neg}
_FLOAT_OPS = {**_ARITHMETIC, "num": float, "**": math.pow,
              **{name: f for name, (_, f, _) in _FUNCTIONS.items()},
              **{name: f for name, (f, _) in _CONDITIONS.items()}, "if": None}
_CASADI_OPS = {**_ARITHMETIC, "num": ca.DM, "**": operator.pow,
               **{name: f for name, (_, _, f) in _FUNCTIONS.items()},
               **{name: f for name, (_, f) in _CONDITIONS.items()}, "if": ca.if_else}
_COMPARISONS = ("==", "<=", ">=")

#: Names that cannot name a variable: the constant and the functions.
RESERVED_NAMES = frozenset({"pi", "if", *_FUNCTIONS})


# ---------------------------------------------------------------- private tree
@dataclass(frozen=True)
class _Node:
    """Tree node; ``op`` is 'num' or 'name' (leaf ``value``), 'neg', '+', '-', '*', '/', '**'
    or a function name, applied to ``args``."""

    op: str
    args: tuple[_Node, ...] = ()
    value: float | str | None = None
    pos: int = 0


# ------------------------------------------------------------------- tokenizer
class _Token(NamedTuple):
    kind: str  # 'num', 'name', 'op', 'cmp' or 'end'
    value: str
    pos: int


_NUMBER = re.compile(r"(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_OPERATORS = ("**", "==", "<=", ">=", "!=", "+", "-", "*", "/", "^", "(", ")", ",", "<", ">", "=")


def _syntax_error(text: str, pos: int, detail: str) -> ExpressionError:
    return ExpressionError(f"malformed expression {text!r} at column {pos}: {detail}", text, pos)


def _suggest(word: str, candidates: list[str]) -> str:
    close = difflib.get_close_matches(word, candidates, n=3)
    return "; did you mean " + " or ".join(map(repr, close)) + "?" if close else ""


def _tokenize(text: str) -> list[_Token]:
    tokens: list[_Token] = []
    i = 0
    while i < len(text):
        ch = text[i]
        if ch.isspace():
            i += 1
        elif m := _NUMBER.match(text, i):
            tokens.append(_Token("num", m.group(), i))
            i = m.end()
        elif m := _NAME.match(text, i):
            name = m.group()
            if name.startswith("__"):
                raise _syntax_error(text, i, "names starting with '__' are not allowed")
            if keyword.iskeyword(name) and not (name == "if" and text[m.end():].lstrip().startswith("(")):
                raise _syntax_error(text, i, f"Python keyword {name!r} is not allowed")
            tokens.append(_Token("name", name, i))
            i = m.end()
        elif op := next((o for o in _OPERATORS if text.startswith(o, i)), None):
            kind = "cmp" if op[0] in "=<>!" else "op"
            tokens.append(_Token(kind, op, i))
            i += len(op)
        elif ch == "." and tokens and (tokens[-1].kind == "name" or tokens[-1].value == ")"):
            raise _syntax_error(text, i, "attribute access is not allowed")
        elif ch in "[]":
            raise _syntax_error(text, i, "indexing with '[ ]' is not allowed")
        elif ch in "'\"":
            raise _syntax_error(text, i, "string literals are not allowed")
        else:
            raise _syntax_error(text, i, f"unexpected {ch!r}")
    tokens.append(_Token("end", "", len(text)))
    return tokens


# ---------------------------------------------------------------------- parser
class _Parser:
    def __init__(self, text: str, tokens: list[_Token]):
        self.text, self.tokens, self.i = text, tokens, 0
        self.names: set[str] = set()

    def peek(self) -> _Token:
        return self.tokens[self.i]

    def take(self) -> _Token:
        self.i += 1
        return self.tokens[self.i - 1]

    def accept(self, *values: str) -> _Token | None:
        tok = self.peek()
        return self.take() if tok.kind == "op" and tok.value in values else None

    def fail(self, tok: _Token, detail: str | None = None) -> NoReturn:
        if detail is None:
            if tok.kind == "end":
                detail = "unexpected end of expression"
            elif tok.value == "=":
                detail = "'=' is not allowed (use '==' for equality)"
            elif tok.kind == "cmp":
                detail = f"comparison {tok.value!r} is not allowed in an expression"
            elif tok.kind in ("num", "name"):
                detail = f"unexpected {'number' if tok.kind == 'num' else 'name'} {tok.value!r}"
            else:
                detail = f"unexpected {tok.value!r}"
        raise _syntax_error(self.text, tok.pos, detail)

    def expect(self, value: str) -> None:
        if not self.accept(value):
            tok = self.peek()
            self.fail(tok, f"expected {value!r}" if tok.kind == "end" else None)

    def parse(self) -> _Node:
        if self.peek().kind == "end":
            self.fail(self.peek(), "empty expression")
        node = self.sum()
        if self.peek().kind != "end":
            self.fail(self.peek())
        return node

    def chain(self, operators: tuple[str, str], operand: Callable[[], _Node]) -> _Node:
        node = operand()  # left-associative chain of binary operators
        while tok := self.accept(*operators):
            node = _Node(tok.value, (node, operand()), pos=tok.pos)
        return node

    def sum(self) -> _Node:
        return self.chain(("+", "-"), self.product)

    def product(self) -> _Node:
        return self.chain(("*", "/"), self.unary)

    def unary(self) -> _Node:
        if tok := self.accept("+", "-"):
            operand = self.unary()
            return _Node("neg", (operand,), pos=tok.pos) if tok.value == "-" else operand
        return self.power()

    def power(self) -> _Node:
        base = self.atom()
        if tok := self.accept("**", "^"):
            return _Node("**", (base, self.unary()), pos=tok.pos)
        return base

    def atom(self) -> _Node:
        tok = self.take()
        if tok.kind == "num":
            return _Node("num", value=float(tok.value), pos=tok.pos)
        if tok.kind == "op" and tok.value == "(":
            node = self.sum()
            self.expect(")")
            return node
        if tok.kind == "name":
            if tok.value == "if":
                self.expect("(")
                return self.conditional(tok)
            if self.accept("("):
                return self.call(tok)
            if tok.value == "pi":
                return _Node("num", value=math.pi, pos=tok.pos)
            if tok.value in _FUNCTIONS:
                self.fail(tok, f"function {tok.value!r} must be called, e.g. {tok.value}(x)")
            self.names.add(tok.value)
            return _Node("name", value=tok.value, pos=tok.pos)
        self.fail(tok)

    def conditional(self, name: _Token) -> _Node:
        left = self.sum()
        tok = self.peek()
        if tok.kind != "cmp" or tok.value not in _CONDITIONS:
            self.fail(tok, "if() needs a comparison first, e.g. if(a > b, x, y)")
        self.take()
        condition = _Node(tok.value, (left, self.sum()), pos=tok.pos)
        branches = []
        for _ in range(2):
            if not self.accept(","):
                self.fail(self.peek(), "if() takes a comparison and two values, e.g. if(a > b, x, y)")
            branches.append(self.sum())
        self.expect(")")
        return _Node("if", (condition, *branches), pos=name.pos)

    def call(self, name: _Token) -> _Node:
        if name.value not in _FUNCTIONS:
            allowed = sorted(_FUNCTIONS)
            raise ExpressionError(
                f"unknown function {name.value!r} in {self.text!r}; allowed: "
                f"{', '.join(allowed)}{_suggest(name.value, allowed)}", self.text, name.pos)
        args = []
        if not self.accept(")"):
            args.append(self.sum())
            while self.accept(","):
                args.append(self.sum())
            self.expect(")")
        arity = _FUNCTIONS[name.value][0]
        if len(args) != arity:
            self.fail(name, f"{name.value}() takes {arity} argument{'s' * (arity > 1)}, got {len(args)}")
        return _Node(name.value, tuple(args), pos=name.pos)


# ------------------------------------------------------------------ evaluation
def _fmt(value: object) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _walk(node: _Node, ops: Mapping[str, Callable], lookup: Callable[[_Node], object], text: str):
    """Evaluate ``node`` with the operations table ``ops`` (the one shared walker)."""
    if node.op == "num":
        return ops["num"](node.value)
    if node.op == "name":
        return lookup(node)
    if node.op == "if" and ops["if"] is None:  # floats: only the branch taken is evaluated
        chosen = node.args[1] if _walk(node.args[0], ops, lookup, text) else node.args[2]
        return _walk(chosen, ops, lookup, text)
    args = [_walk(arg, ops, lookup, text) for arg in node.args]
    try:
        return ops[node.op](*args)
    except (ArithmeticError, ValueError) as err:
        shown = [_fmt(a) for a in args]
        if node.op in _FUNCTIONS:
            what = f"{node.op}({', '.join(shown)})"
        else:
            what = f"-({shown[0]})" if node.op == "neg" else f" {node.op} ".join(shown)
        raise ExpressionError(f"cannot evaluate {text!r} at column {node.pos}: "
                              f"math error in {what} ({err})", text, node.pos) from None


@dataclass(frozen=True)
class Expression:
    """A parsed expression; create it with :func:`parse`.

    Attributes
    ----------
    text : str
        The source text (``str(value)`` when built from a number).
    names : frozenset of str
        Free variable names used (not function names, not ``pi``).
    """

    text: str
    names: frozenset[str]
    _tree: _Node = field(repr=False, compare=False)

    @property
    def is_constant(self) -> bool:
        """True if the expression has no free names."""
        return not self.names

    def _lookup(self, node: _Node, env: Mapping[str, object]) -> object:
        if node.value in env:
            return env[node.value]
        known = sorted(str(k) for k in env if k != "pi")
        raise ExpressionError(
            f"unknown name {node.value!r} in {self.text!r}; known names: "
            f"{', '.join(known) or '(none)'}{_suggest(node.value, known)}", self.text, node.pos)

    def to_sx(self, env: Mapping[str, object]) -> ca.SX:
        """Build the expression with CasADi operations.

        Parameters
        ----------
        env : Mapping[str, object]
            Values of the free names: CasADi SX/MX/DM or floats (``'pi'`` is ignored).

        Returns
        -------
        casadi.SX
            The expression (an MX if any used value is MX); ``1/0`` gives ``inf``.
        """
        def lookup(node: _Node) -> object:
            value = self._lookup(node, env)
            if isinstance(value, (ca.SX, ca.MX, ca.DM)):
                return value
            try:
                return ca.DM(value)
            except (NotImplementedError, TypeError, ValueError, RuntimeError):
                raise ExpressionError(f"value of {node.value!r} in {self.text!r} must be a number "
                                      f"or a casadi expression, got {type(value).__name__}",
                                      self.text, node.pos) from None

        result = self._guarded(_CASADI_OPS, lookup)
        return result if isinstance(result, (ca.SX, ca.MX)) else ca.SX(result)

    def condition_margins(self, env: Mapping[str, object]) -> list:
        """The margin of the comparison of every ``if`` in the expression, built like
        :meth:`to_sx`: ``lhs - rhs`` for ``>`` and ``>=``, ``rhs - lhs`` for ``<`` and ``<=``
        (positive where the comparison holds); ``==`` and ``!=`` have none."""
        margins: list = []

        def visit(node: _Node) -> None:
            if node.op == "if":
                cond = node.args[0]
                if cond.op in (">", ">=", "<", "<="):
                    lhs, rhs = (Expression("", frozenset(), arg).to_sx(env) for arg in cond.args)
                    margins.append(lhs - rhs if cond.op in (">", ">=") else rhs - lhs)
            for arg in node.args:
                visit(arg)

        visit(self._tree)
        return margins

    def _guarded(self, ops: Mapping[str, Callable], lookup: Callable[[_Node], object]):
        try:
            return _walk(self._tree, ops, lookup, self.text)
        except RecursionError:
            raise ExpressionError(f"expression {self.text[:40]!r}... is nested too deeply", self.text) from None

    def evaluate(self, env: Mapping[str, float]) -> float:
        """Evaluate to a float with the ``math`` module.

        Parameters
        ----------
        env : Mapping[str, float]
            Numeric values of the free names (``'pi'`` is ignored).

        Raises
        ------
        ExpressionError
            For a missing name, a non-numeric value or a math error (``log(-1)``, ``1/0``).
        """
        def lookup(node: _Node) -> float:
            value = self._lookup(node, env)
            try:
                if isinstance(value, (ca.SX, ca.MX)):
                    value = ca.evalf(value)  # float() of a free SX symbol would be nan
                return float(value)
            except (TypeError, ValueError, RuntimeError):
                raise ExpressionError(f"value of {node.value!r} in {self.text!r} must be a number, "
                                      f"got {type(value).__name__}", self.text, node.pos) from None

        return float(self._guarded(_FLOAT_OPS, lookup))


def _build(tokens: list[_Token], error_text: str, text: str) -> Expression:
    parser = _Parser(error_text, tokens)
    tree = parser.parse()
    return Expression(text, frozenset(parser.names), tree)


def parse(text: str | int | float) -> Expression:
    """Parse an expression string; ints and floats give constant expressions.

    Raises
    ------
    ExpressionError
        For malformed text, unknown functions, or a value that is not a str/number (bool).
    """
    if isinstance(text, bool) or not isinstance(text, (str, numbers.Real)):
        raise ExpressionError(f"expected a number or an expression string, got {type(text).__name__}")
    if not isinstance(text, str):
        try:
            return Expression(str(text), frozenset(), _Node("num", value=float(text)))
        except OverflowError:
            raise ExpressionError(f"the number {str(text)[:20]}... is too large", str(text)[:40]) from None
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"expression of {len(text)} characters is too long (at most {MAX_LENGTH})", text)
    try:
        return _build(_tokenize(text), text, text)
    except RecursionError:
        raise ExpressionError(f"expression {text[:40]!r}... is nested too deeply", text) from None


def parse_comparison(text: str, operators: tuple[str, ...] = _COMPARISONS) -> tuple[Expression, str, Expression]:
    """Parse ``"lhs OP rhs"`` with exactly one top-level OP among ``operators`` (by default
    ``==``, ``<=``, ``>=``; a condition allows ``<``, ``<=``, ``>``, ``>=``).

    Returns
    -------
    tuple of (Expression, str, Expression)
        Left side, operator, right side.
    """
    if not isinstance(text, str):
        raise ExpressionError(f"expected a comparison string, got {type(text).__name__}")
    tokens = _tokenize(text)
    found, depth = [], 0
    allowed = ", ".join(repr(o) for o in operators)
    for i, tok in enumerate(tokens):
        depth += (tok.value == "(") - (tok.value == ")") if tok.kind == "op" else 0
        if tok.kind == "cmp" and depth == 0:
            if tok.value not in operators:
                raise _syntax_error(text, tok.pos, f"operator {tok.value!r} is not allowed; use one of {allowed}")
            found.append(i)
    if len(found) != 1:
        where = tokens[found[1]].pos if found else None
        raise ExpressionError(f"malformed comparison {text!r}: expected exactly one of "
                              f"{allowed} at top level, found {len(found)}", text, where)
    i = found[0]
    op = tokens[i]
    if i == 0 or tokens[i + 1].kind == "end":
        side = "left" if i == 0 else "right"
        raise _syntax_error(text, op.pos, f"missing {side}-hand side of {op.value!r}")
    left = _build(tokens[:i] + [_Token("end", "", op.pos)], text, text[:op.pos].strip())
    right = _build(tokens[i + 1:], text, text[op.pos + len(op.value):].strip())
    return left, op.value, right
