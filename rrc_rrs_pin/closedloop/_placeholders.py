"""``${name}`` placeholders and the arithmetic of derived values: the text layer under URDF templates.

``render_template`` fills a URDF template's placeholders; ``evaluate_expression``
computes a template's [derived] values (see ``_template`` for the file format).
Both are plain text and arithmetic, so ``_loading`` can render a template
without the template files' reader, which itself loads designs through ``_loading``.
"""

from __future__ import annotations

import ast
import math
import re
from collections.abc import Mapping

from ._errors import ParameterError, unknown_name_message

PLACEHOLDER = re.compile(r"\$\{([^}]*)\}")
"""A placeholder: ``${name}``."""

IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")

FUNCTIONS = {"sqrt": math.sqrt, "sin": math.sin, "cos": math.cos, "tan": math.tan, "atan2": math.atan2}
"""What a [derived] expression may call; ``pi`` is its one constant."""

_OPERATORS = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
              ast.Div: lambda a, b: a / b, ast.Pow: lambda a, b: a**b}  # fmt: skip


def render_template(text: str, values: Mapping[str, float], *, source: str = "template") -> str:
    """The text with every ``${name}`` replaced by ``repr(values[name])``.

    Raises:
        ParameterError: a placeholder is not an identifier, or has no value
            (naming the line and the closest valid name).
    """

    def value(match: re.Match) -> str:
        name = match.group(1)
        line = text.count("\n", 0, match.start()) + 1
        if not IDENTIFIER.match(name):
            raise ParameterError(f"{source} line {line}: '${{{name}}}' is not a placeholder; write ${{name}} with one identifier")
        if name not in values:
            raise ParameterError(f"{source} line {line}: ${{{name}}} has no value: " + unknown_name_message("placeholder", name, values))
        return repr(float(values[name]))

    return PLACEHOLDER.sub(value, text)


def evaluate_expression(expression: str, names: Mapping[str, float], *, source: str) -> float:
    """The value of an arithmetic expression over ``names`` (no attribute, no subscript, no other call)."""
    try:
        tree = ast.parse(expression, mode="eval")
    except SyntaxError:
        raise ParameterError(f"{source}: {expression!r} is not an arithmetic expression") from None

    def walk(node: ast.AST) -> float:
        if isinstance(node, ast.Expression):
            return walk(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            return float(node.value)
        if isinstance(node, ast.Name):
            if node.id == "pi":
                return math.pi
            if node.id not in names:
                raise ParameterError(f"{source}: " + unknown_name_message("name", node.id, [*names, "pi"]))
            return float(names[node.id])
        if isinstance(node, ast.BinOp) and type(node.op) in _OPERATORS:
            return _OPERATORS[type(node.op)](walk(node.left), walk(node.right))
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            return -walk(node.operand) if isinstance(node.op, ast.USub) else walk(node.operand)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in FUNCTIONS and not node.keywords:
            return FUNCTIONS[node.func.id](*(walk(a) for a in node.args))
        raise ParameterError(f"{source}: {expression!r} uses {ast.unparse(node)!r}; only numbers, names, + - * / ** and "
                             f"{', '.join(FUNCTIONS)} are allowed")  # fmt: skip

    try:
        result = walk(tree)
    except (ValueError, ZeroDivisionError, TypeError, OverflowError) as error:
        raise ParameterError(f"{source}: {expression!r} cannot be evaluated with these parameters: {error}") from None
    if isinstance(result, complex) or not math.isfinite(result):
        raise ParameterError(f"{source}: {expression!r} gives {result!r} with these parameters; the design is not realisable")
    return float(result)


__all__ = ["FUNCTIONS", "IDENTIFIER", "PLACEHOLDER", "evaluate_expression", "render_template"]
