"""Derive a fast path from readable code: a function with some of its calls replaced by the
callees' bodies (Python's per-call cost is a large share of a small kernel).

``inlined(fn, callees)`` rewrites every statement ``targets = callee(args)`` of ``fn`` whose
callee is in ``callees`` into the callee's statements, its parameters bound to the call's
arguments and its locals renamed apart, the final ``return value`` becoming
``targets = value``. The operations are the callee's, in its order, so the result is
bit-identical to ``fn``. A callee qualifies when its body is straight-line code that ends in its
only ``return`` and never assigns a parameter. Without the source (a byte-code-only install)
``fn`` itself is returned.
"""

from __future__ import annotations

import ast
import inspect
import textwrap
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])


def _function_def(fn: Callable[..., Any]) -> ast.FunctionDef:
    tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
    node = tree.body[0]
    if not isinstance(node, ast.FunctionDef):
        raise TypeError(f"{fn.__name__}: not a plain function")
    node.decorator_list = []
    node.returns = None  # annotations are not needed to run (and may name TYPE_CHECKING types)
    for a in node.args.args:
        a.annotation = None
    return node


def _body(node: ast.FunctionDef) -> list[ast.stmt]:
    """The statements after the docstring."""
    body = node.body
    first = body[0]
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
        return body[1:]
    return body


class _Rename(ast.NodeTransformer):
    def __init__(self, names: dict[str, ast.expr]) -> None:
        self.names = names

    def visit_Name(self, node: ast.Name) -> ast.expr:
        new = self.names.get(node.id)
        if new is None:
            return node
        out = ast.Name(new.id, node.ctx) if isinstance(new, ast.Name) else new
        return ast.copy_location(out, node)


def _expand(callee: ast.FunctionDef, call: ast.Call, targets: list[ast.expr], tag: str) -> list[
    ast.stmt
]:
    """The callee's statements for one call site, binding the call's targets."""
    params = [a.arg for a in callee.args.args]
    if call.keywords or len(call.args) != len(params) or callee.args.vararg:
        raise TypeError(f"{callee.name}: inline only positional calls with every argument")
    body = [_copy(s) for s in _body(callee)]
    ret = body.pop()
    if not isinstance(ret, ast.Return) or ret.value is None:
        raise TypeError(f"{callee.name}: must end in its only return")
    stored = {n.id for s in body for n in ast.walk(s)
              if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)}
    if any(isinstance(n, ast.Return) for s in body for n in ast.walk(s)) or stored & set(params):
        raise TypeError(f"{callee.name}: a second return, or a parameter assigned")
    names: dict[str, ast.expr] = {}
    out: list[ast.stmt] = []
    for p, arg in zip(params, call.args):
        if isinstance(arg, ast.Name):
            names[p] = arg
        else:  # an expression argument: evaluated once, in order, as in the call
            names[p] = ast.Name(f"_{tag}_{p}", ast.Load())
            out.append(ast.Assign([ast.Name(f"_{tag}_{p}", ast.Store())], arg))
    names.update({v: ast.Name(f"_{tag}_{v}", ast.Load()) for v in stored})
    rename = _Rename(names)
    out += [rename.visit(s) for s in body]
    out.append(ast.Assign(targets, rename.visit(ret.value)))
    return out


def _copy(node: ast.stmt) -> ast.stmt:
    return ast.parse(ast.unparse(node)).body[0]


class _Inline(ast.NodeTransformer):
    def __init__(self, callees: dict[str, ast.FunctionDef]) -> None:
        self.callees = callees
        self.sites = 0

    def visit_Assign(self, node: ast.Assign) -> Any:
        v = node.value
        if isinstance(v, ast.Call) and isinstance(v.func, ast.Name) and v.func.id in self.callees:
            self.sites += 1
            return _expand(self.callees[v.func.id], v, node.targets, f"i{self.sites}")
        return node


def inlined(fn: F, callees: Sequence[Callable[..., Any]]) -> F:
    """``fn`` with its calls of ``callees`` replaced by their bodies (see the module)."""
    try:
        node = _function_def(fn)
        defs = {c.__name__: _function_def(c) for c in callees}
    except (OSError, TypeError):  # no source at run time: the readable function serves
        return fn
    inliner = _Inline(defs)
    node = inliner.visit(node)
    if inliner.sites == 0:
        raise TypeError(f"{fn.__name__}: no call of {sorted(defs)} to inline")
    module = ast.fix_missing_locations(ast.Module([node], type_ignores=[]))
    namespace: dict[str, Any] = {}
    exec(compile(module, f"<inlined {fn.__module__}.{fn.__name__}>", "exec"), fn.__globals__,
         namespace)
    fast: F = namespace[fn.__name__]
    fast.__doc__ = fn.__doc__
    fast.__wrapped__ = fn  # type: ignore[attr-defined]
    return fast
