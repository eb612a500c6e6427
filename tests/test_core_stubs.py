"""``python/wmaudit/_core.pyi`` describes the compiled binding as it is: the same functions,
classes and constants, each function with the binding's parameters in order and the same ones
optional (pyo3 records every ``#[pyfunction]``'s signature in ``__text_signature__``)."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import wmaudit
from wmaudit import _core

STUBS = Path(wmaudit.__file__).parent / "_core.pyi"


def _stub_module() -> ast.Module:
    return ast.parse(STUBS.read_text())


def _parameters(node: ast.FunctionDef) -> list[tuple[str, bool]]:
    """(name, has a default) for each parameter of a stub, ``self`` left out."""
    args = node.args
    positional = [*args.posonlyargs, *args.args]
    defaults = [False] * (len(positional) - len(args.defaults)) + [True] * len(args.defaults)
    out = [(a.arg, d) for a, d in zip(positional, defaults)]
    out += [(a.arg, d is not None) for a, d in zip(args.kwonlyargs, args.kw_defaults)]
    return [p for p in out if p[0] != "self"]


def _binding(obj: object) -> list[tuple[str, bool]]:
    signature = inspect.signature(obj)  # type: ignore[arg-type]
    return [(name, p.default is not inspect.Parameter.empty) for name, p in signature.parameters.items() if name != "self"]


def test_every_binding_function_has_a_stub_with_its_signature() -> None:
    stubs = {n.name: n for n in _stub_module().body if isinstance(n, ast.FunctionDef)}
    functions = {name for name in dir(_core) if inspect.isbuiltin(getattr(_core, name))}
    assert functions == set(stubs), (sorted(functions - set(stubs)), sorted(set(stubs) - functions))
    for name in sorted(functions):
        assert _binding(getattr(_core, name)) == _parameters(stubs[name]), name


def test_every_binding_class_and_constant_has_a_stub() -> None:
    module = _stub_module()
    classes = {n.name: n for n in module.body if isinstance(n, ast.ClassDef)}
    constants = {n.target.id for n in module.body if isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name)}
    assert {name for name in dir(_core) if isinstance(getattr(_core, name), type)} == set(classes)
    public = {name for name in _core.__all__} if hasattr(_core, "__all__") else set()
    assert {name for name in public if not callable(getattr(_core, name))} <= constants
    for name, node in classes.items():
        cls = getattr(_core, name)
        methods = {n.name: n for n in node.body if isinstance(n, ast.FunctionDef)}
        binding = {m for m in dir(cls) if not m.startswith("_") and callable(getattr(cls, m))}
        assert binding == {m for m in methods if not m.startswith("_")}, name
        assert _binding(cls) == _parameters(methods["__init__"]), f"{name}.__init__"
        for method in sorted(binding):
            assert _binding(getattr(cls, method)) == _parameters(methods[method]), f"{name}.{method}"
