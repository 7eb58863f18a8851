"""Safe parsing of phase expressions such as ``pi``, ``0.5pi``, ``3*pi/2`` or ``-pi/4``.

A tiny recursive-descent parser over numbers, ``pi`` (or ``π``), ``+ - * /`` and parentheses.
A number directly followed by ``pi`` multiplies it (``1.5pi``). Nothing is ever passed to ``eval``.
"""

from __future__ import annotations

import math
import re

_TOKEN = re.compile(r"\s*(?:(\d+\.\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?|(pi|π)|([-+*/()]))")
_MAX_LEN = 64


class PhaseSyntaxError(ValueError):
    """A phase expression that is not a number, ``pi`` or arithmetic of the two."""


def _tokenize(text: str) -> list[tuple[str, str]]:
    tokens: list[tuple[str, str]] = []
    pos = 0
    text = text.rstrip()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None or m.end() == pos:
            raise PhaseSyntaxError(f"unexpected character {text[pos:].lstrip()[:1]!r} in phase {text!r}")
        if m.group(1) is not None:
            tokens.append(("num", m.group(0).strip()))
        elif m.group(2) is not None:
            tokens.append(("pi", "pi"))
        else:
            tokens.append(("op", m.group(3)))
        pos = m.end()
    return tokens


class _Parser:
    def __init__(self, text: str):
        self.text = text
        self.tokens = _tokenize(text)
        self.i = 0

    def peek(self) -> tuple[str, str] | None:
        return self.tokens[self.i] if self.i < len(self.tokens) else None

    def take(self) -> tuple[str, str]:
        tok = self.peek()
        if tok is None:
            raise PhaseSyntaxError(f"phase {self.text!r} ends early")
        self.i += 1
        return tok

    def expr(self) -> float:  # expr := term (('+'|'-') term)*
        value = self.term()
        while (tok := self.peek()) is not None and tok[1] in "+-" and tok[0] == "op":
            self.take()
            value = value + self.term() if tok[1] == "+" else value - self.term()
        return value

    def term(self) -> float:  # term := unary (('*'|'/') unary)*
        value = self.unary()
        while (tok := self.peek()) is not None and tok[0] == "op" and tok[1] in "*/":
            self.take()
            rhs = self.unary()
            if tok[1] == "/":
                if rhs == 0:
                    raise PhaseSyntaxError(f"division by zero in phase {self.text!r}")
                value /= rhs
            else:
                value *= rhs
        return value

    def unary(self) -> float:  # unary := ('-'|'+') unary | atom
        tok = self.peek()
        if tok is not None and tok[0] == "op" and tok[1] in "+-":
            self.take()
            return -self.unary() if tok[1] == "-" else self.unary()
        return self.atom()

    def atom(self) -> float:  # atom := number ['pi'] | 'pi' | '(' expr ')'
        kind, text = self.take()
        if kind == "num":
            value = float(text)
            nxt = self.peek()
            if nxt is not None and nxt[0] == "pi":  # implicit product: 0.5pi
                self.take()
                value *= math.pi
            return value
        if kind == "pi":
            return math.pi
        if text == "(":
            value = self.expr()
            if self.take()[1] != ")":
                raise PhaseSyntaxError(f"missing ')' in phase {self.text!r}")
            return value
        raise PhaseSyntaxError(f"unexpected {text!r} in phase {self.text!r}")


def parse_phase(value: object) -> float:
    """A phase in radians from a number or an expression string."""
    if isinstance(value, bool):
        raise PhaseSyntaxError("a phase is a number or an expression like '0.5pi', not a boolean")
    if isinstance(value, (int, float)):
        result = float(value)
    elif isinstance(value, str):
        if len(value) > _MAX_LEN:
            raise PhaseSyntaxError(f"phase expression longer than {_MAX_LEN} characters")
        parser = _Parser(value)
        if not parser.tokens:
            raise PhaseSyntaxError("empty phase expression")
        result = parser.expr()
        if parser.peek() is not None:
            raise PhaseSyntaxError(f"unexpected {parser.peek()[1]!r} in phase {value!r}")
    else:
        raise PhaseSyntaxError(f"a phase is a number or an expression like '0.5pi', got {type(value).__name__}")
    if not math.isfinite(result):
        raise PhaseSyntaxError(f"phase {value!r} is not finite")
    return result


def format_phase(value: float) -> float | str:
    """The shortest exact YAML form: ``'1.5pi'`` for quarter multiples of pi, else the float."""
    if value == 0.0:
        return 0.0
    scaled = value / math.pi * 4
    if not math.isfinite(scaled):  # |value| near the float maximum: no quarter form, and round() would fail
        return value
    quarters = round(scaled)
    multiple = quarters / 4
    if quarters != 0 and multiple * math.pi == value:
        if multiple == 1:
            return "pi"
        return f"{multiple:.17g}pi"  # all digits: ':g' would round 10000.25 to 10000.2
    return value
