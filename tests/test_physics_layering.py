"""The physics package's imports run one way (issue 15): no module imports one that
imports it back, at module level or inside a function."""
import ast
from pathlib import Path

import catheter_physics as cp

PKG = Path(cp.__file__).parent


def _module(path):
    rel = path.relative_to(PKG).with_suffix("")
    parts = list(rel.parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path):
    """Package-internal modules that `path` imports anywhere in its body."""
    mod = _module(path)
    is_pkg = path.name == "__init__.py"
    here = mod.split(".") if mod else []
    base = here if is_pkg else here[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            anchor = base[:len(base) - (node.level - 1)] if node.level > 1 else base
            target = ".".join(anchor + (node.module.split(".") if node.module else []))
            names = [target] if node.module else []
            # "from . import x" / "from .pkg import mod": a submodule if such a file exists
            for alias in node.names:
                sub = ".".join(filter(None, [target, alias.name]))
                if (PKG / Path(*sub.split("."))).with_suffix(".py").exists() or (PKG / Path(*sub.split("."))).is_dir():
                    names.append(sub)
            out.update(n for n in names if n != mod)
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            name = node.module if isinstance(node, ast.ImportFrom) else node.names[0].name
            assert not (name or "").startswith("catheter_physics"), f"{path}: absolute self-import"
    return out


def test_physics_imports_form_no_cycle():
    graph = {_module(p): _imports(p) for p in PKG.rglob("*.py")}
    assert {"model", "forces", "state", "solvers.implicit", "solvers.explicit"} <= graph.keys()
    state = {}

    def visit(m, stack):
        state[m] = 1
        for d in graph.get(m, ()):
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack + [d]))
            if state.get(d) is None:
                visit(d, stack + [d])
        state[m] = 2

    for m in graph:
        if state.get(m) is None:
            visit(m, [m])
    # the solvers never reach back up to the model that dispatches to them
    assert "model" not in graph["solvers.implicit"] | graph["solvers.explicit"]


def test_paper_solver_refuses_the_coulomb_law():
    """The explicit scheme only implements Appendix A: the combination is refused, not
    silently run with the other law."""
    try:
        cp.build_model(cp.Params(solver="paper", friction_law="coulomb"))
    except cp.ModelError as e:
        assert e.name == "friction.law" and "ikuta" in str(e)
    else:
        raise AssertionError("solver='paper' with friction_law='coulomb' was accepted")
