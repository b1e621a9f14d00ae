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

Limits (an :class:`ExpressionError` beyond them, so that parsing, building CasADi
expressions and evaluating never exhaust Python's recursion limit of about 1000 frames;
the shipped problem files stay below 6 levels and 15 nodes):

- :data:`MAX_LENGTH` characters of text (an expression, or a whole comparison);
- :data:`MAX_NESTING` levels of parentheses, function calls, signs and exponents nested
  inside each other while parsing (``((1))`` is 2, ``-sin(-x)`` is 3);
- :data:`MAX_DEPTH` levels of operations in the parsed tree (operations on its longest path
  from the root to a number or name): a chain ``a + b + c + ...`` of n terms is n - 1 levels;
- :data:`MAX_NODES` numbers, names and operations in the tree.
"""

from __future__ import annotations

import difflib
import keyword
import math
import numbers
import operator
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import NamedTuple, NoReturn

import casadi as ca

from .correlations import clift_grace_weber, clift_grace_weber_sx
from .messages import ECHO_LIMIT, shorten

__all__ = ["ExpressionError", "Expression", "RESERVED_NAMES", "MAX_LENGTH", "MAX_NESTING", "MAX_DEPTH",
           "MAX_NODES", "parse", "parse_comparison"]

#: Longest expression text accepted (also of a whole comparison).
MAX_LENGTH = 2_000

#: Deepest nesting of parentheses, calls, signs and exponents accepted by the parser (a level
#: costs the recursive-descent parser up to 8 Python frames).
MAX_NESTING = 50

#: Deepest tree accepted: the one walker recurses once per level.
MAX_DEPTH = 200

#: Most nodes (numbers, names, operations) of a tree accepted.
MAX_NODES = 1_000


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


def _excerpt(text: str, pos: int | None = None) -> str:
    """The text to quote in a message: all of it when short, else about
    :data:`~launchopt.messages.ECHO_LIMIT` characters around column ``pos`` (or from the
    start), cuts marked with ``...``."""
    if len(text) <= ECHO_LIMIT:
        return text
    if pos is None or pos < ECHO_LIMIT // 2:
        return shorten(text)
    start = min(pos - ECHO_LIMIT // 2, len(text) - ECHO_LIMIT)
    return "..." + shorten(text[start:], ECHO_LIMIT)


def _syntax_error(text: str, pos: int, detail: str) -> ExpressionError:
    return ExpressionError(f"malformed expression {_excerpt(text, pos)!r} at column {pos}: {detail}", text, pos)


def _too_long(text: str) -> ExpressionError:
    return ExpressionError(f"expression of {len(text)} characters is too long (at most {MAX_LENGTH}): "
                           f"{_excerpt(text)!r}", text)


def _too_deep(text: str, pos: int | None = None) -> ExpressionError:
    return ExpressionError(f"expression {_excerpt(text, pos)!r} is nested too deeply: more than {MAX_NESTING} "
                           "levels of parentheses, function calls, signs or exponents", text, pos)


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
        self.depth = 0  # parentheses, calls, signs and exponents open around the current token

    def enter(self, tok: _Token) -> None:
        """One level deeper (checked against MAX_NESTING before the parser recurses)."""
        self.depth += 1
        if self.depth > MAX_NESTING:
            raise _too_deep(self.text, tok.pos)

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
            self.enter(tok)
            operand = self.unary()
            self.depth -= 1
            return _Node("neg", (operand,), pos=tok.pos) if tok.value == "-" else operand
        return self.power()

    def power(self) -> _Node:
        base = self.atom()
        if tok := self.accept("**", "^"):
            self.enter(tok)
            exponent = self.unary()
            self.depth -= 1
            return _Node("**", (base, exponent), pos=tok.pos)
        return base

    def atom(self) -> _Node:
        tok = self.take()
        if tok.kind == "num":
            return _Node("num", value=float(tok.value), pos=tok.pos)
        if tok.kind == "op" and tok.value == "(":
            self.enter(tok)
            node = self.sum()
            self.expect(")")
            self.depth -= 1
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
                f"unknown function {shorten(name.value)!r} in {_excerpt(self.text, name.pos)!r}; allowed: "
                f"{', '.join(allowed)}{_suggest(name.value, allowed)}", self.text, name.pos)
        args = []
        self.enter(name)
        if not self.accept(")"):
            args.append(self.sum())
            while self.accept(","):
                args.append(self.sum())
            self.expect(")")
        self.depth -= 1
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
    args = []
    for arg in node.args:  # a loop, not a comprehension: one Python frame per level of the tree
        args.append(_walk(arg, ops, lookup, text))
    try:
        return ops[node.op](*args)
    except (ArithmeticError, ValueError) as err:
        shown = [shorten(_fmt(a)) for a in args]
        if node.op in _FUNCTIONS:
            what = f"{node.op}({', '.join(shown)})"
        else:
            what = f"-({shown[0]})" if node.op == "neg" else f" {node.op} ".join(shown)
        raise ExpressionError(f"cannot evaluate {_excerpt(text, node.pos)!r} at column {node.pos}: "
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
            f"unknown name {shorten(node.value)!r} in {_excerpt(self.text, node.pos)!r}; known names: "
            f"{shorten(', '.join(known), 400) or '(none)'}{_suggest(node.value, known)}", self.text, node.pos)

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
                raise ExpressionError(f"value of {node.value!r} in {_excerpt(self.text, node.pos)!r} must be a "
                                      f"number or a casadi expression, got {type(value).__name__}",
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
        except RecursionError:  # a last guard: parse() bounds the tree's depth far below the limit
            raise ExpressionError(f"expression {_excerpt(self.text)!r} is nested too deeply", self.text) from None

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
                raise ExpressionError(f"value of {node.value!r} in {_excerpt(self.text, node.pos)!r} must be a "
                                      f"number, got {type(value).__name__}", self.text, node.pos) from None

        return float(self._guarded(_FLOAT_OPS, lookup))


def _measure(tree: _Node) -> tuple[int, int]:
    """Depth (operations on the longest path from the root to a leaf) and node count of a
    tree, without recursion."""
    depth = nodes = 0
    stack = [(tree, 0)]
    while stack:
        node, above = stack.pop()
        nodes += 1
        level = above + bool(node.args)
        depth = max(depth, level)
        stack.extend((arg, level) for arg in node.args)
    return depth, nodes


def _build(tokens: list[_Token], error_text: str, text: str) -> Expression:
    parser = _Parser(error_text, tokens)
    try:
        tree = parser.parse()
    except RecursionError:  # a last guard: the parser stops at MAX_NESTING levels long before
        raise _too_deep(error_text) from None
    depth, nodes = _measure(tree)
    if depth > MAX_DEPTH:
        raise ExpressionError(f"expression {_excerpt(text)!r} is nested too deeply: {depth} levels of operations "
                              f"(at most {MAX_DEPTH}; a chain a + b + c ... of n terms is n - 1 levels)", error_text)
    if nodes > MAX_NODES:
        raise ExpressionError(f"expression {_excerpt(text)!r} is too large: {nodes} numbers, names and operations "
                              f"(at most {MAX_NODES})", error_text)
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
            value = float(text)
        except OverflowError:  # str() of an int of more than 4300 digits would raise too
            digits = int(int(text).bit_length() * math.log10(2)) + 1
            raise ExpressionError(f"the number of about {digits} digits is too large (at most about 1.8e308)") \
                from None
        return Expression(str(text), frozenset(), _Node("num", value=value))
    if len(text) > MAX_LENGTH:
        raise _too_long(text)
    return _build(_tokenize(text), text, text)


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
    if len(text) > MAX_LENGTH:
        raise _too_long(text)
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
        raise ExpressionError(f"malformed comparison {_excerpt(text, where)!r}: expected exactly one of "
                              f"{allowed} at top level, found {len(found)}", text, where)
    i = found[0]
    op = tokens[i]
    if i == 0 or tokens[i + 1].kind == "end":
        side = "left" if i == 0 else "right"
        raise _syntax_error(text, op.pos, f"missing {side}-hand side of {op.value!r}")
    left = _build(tokens[:i] + [_Token("end", "", op.pos)], text, text[:op.pos].strip())
    right = _build(tokens[i + 1:], text, text[op.pos + len(op.value):].strip())
    return left, op.value, right
