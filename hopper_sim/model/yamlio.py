"""YAML as hopper_sim reads it: numbers are decimal numbers, syntax errors name file and line.

PyYAML implements YAML 1.1, where ``1e-3`` is a *string* (a float needs a
point), while ``0x10`` is 16, ``010`` is 8, ``1_0`` is 10 and ``1:30`` is 90.
A parameter typed by a person is none of those: here a number is what YAML
1.2's core schema calls one -- ``[-+]?digits``, or a decimal with a point
and/or an exponent (``0.25``, ``1e-3``, ``1e6``, ``0.5e0``, ``.inf``,
``.nan``) -- and any other spelling stays a string, which the parameter groups
refuse with "expected a number".  rcl's own parser (the nodes' ``--params-file``)
reads ``1e-3`` as a double too.

Every scenario file, params file and ``--set`` value goes through :func:`load`.
"""
from __future__ import annotations

import re
from typing import Any

import yaml

__all__ = ["Loader", "YAMLSyntaxError", "load"]

_INT = re.compile(r"^[-+]?[0-9]+$")
_FLOAT = re.compile(r"""^(?:[-+]?(?:[0-9]+\.[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?
                        |[-+]?[0-9]+[eE][-+]?[0-9]+
                        |[-+]?\.(?:inf|Inf|INF)
                        |\.(?:nan|NaN|NAN))$""", re.X)
_NUMERIC = {"tag:yaml.org,2002:int", "tag:yaml.org,2002:float"}


class YAMLSyntaxError(ValueError):
    """Text that is not YAML; the message is ``source:line:column: problem``."""

    def __init__(self, source: str, line: int, column: int, problem: str) -> None:
        self.source, self.line, self.column, self.problem = source, line, column, problem
        super().__init__(f"{source}:{line}:{column}: not valid YAML: {problem}")


class Loader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 core numbers (see the module doc)."""


# drop YAML 1.1's int / float rules, keep the rest (bool, null, timestamps are never
# parameters but stay what PyYAML makes of them)
Loader.yaml_implicit_resolvers = {
    ch: [(tag, rx) for tag, rx in rules if tag not in _NUMERIC]
    for ch, rules in yaml.SafeLoader.yaml_implicit_resolvers.items()}
Loader.add_implicit_resolver("tag:yaml.org,2002:int", _INT, list("-+0123456789"))
Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+.0123456789"))


def _int(loader: Loader, node: yaml.Node) -> Any:
    text = loader.construct_scalar(node)
    # an explicit !!int tag may carry any spelling: refuse what is not decimal
    if not _INT.match(text):
        raise yaml.constructor.ConstructorError(None, None, f"not a decimal integer: {text!r}",
                                                node.start_mark)
    return int(text, 10)


def _float(loader: Loader, node: yaml.Node) -> Any:
    text = loader.construct_scalar(node)
    if not _FLOAT.match(text) and not _INT.match(text):
        raise yaml.constructor.ConstructorError(None, None, f"not a decimal number: {text!r}",
                                                node.start_mark)
    body = text.lstrip("+-")
    if body[:1] == "." and body[1:].isalpha():     # .inf, -.inf, .nan
        return float(text.replace(".", "", 1))
    return float(text)


Loader.add_constructor("tag:yaml.org,2002:int", _int)
Loader.add_constructor("tag:yaml.org,2002:float", _float)


def _syntax_error(exc: yaml.YAMLError, source: str) -> YAMLSyntaxError:
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    problem = getattr(exc, "problem", None) or str(exc)
    context, start = getattr(exc, "context", None), getattr(exc, "context_mark", None)
    if start is not None and "<stream end>" in problem:
        # an unclosed bracket or quote is found at the end: the line that opened it helps
        mark = start
    if context:
        problem = f"{problem} ({context})"
    line, col = (mark.line + 1, mark.column + 1) if mark is not None else (1, 1)
    return YAMLSyntaxError(source, line, col, problem)


def load(text: str, source: str) -> Any:
    """Parse ``text`` (named ``source`` in errors: a path, or ``--set KEY``)."""
    try:
        return yaml.load(text, Loader=Loader)  # Loader: a SafeLoader
    except yaml.YAMLError as exc:
        raise _syntax_error(exc, source) from None


def compose(text: str, source: str) -> yaml.Node | None:
    """The node tree (for line numbers), with :func:`load`'s errors."""
    try:
        return yaml.compose(text, Loader=Loader)
    except yaml.YAMLError as exc:
        raise _syntax_error(exc, source) from None
