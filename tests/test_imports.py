"""The package's modules import one another without cycles, each on its own in a fresh interpreter,
and the layers point one way, package by package: envs / rl / objectives never import train /
analysis, train never imports analysis (the analysis reads runs; runs do not draw), and no two
subpackages (or top-level modules) import each other in a cycle."""
import ast
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PKG = os.path.join(ROOT, "jaxskills")


def modules() -> dict:
    """{module name: path} of every module of the package."""
    out = {}
    for d, _, files in os.walk(PKG):
        for f in files:
            if f.endswith(".py"):
                rel = os.path.relpath(os.path.join(d, f), ROOT)[:-3].replace(os.sep, ".")
                out[rel[:-len(".__init__")] if rel.endswith(".__init__") else rel] = os.path.join(d, f)
    return out


def imports(path, mods) -> set:
    """The package modules `path` imports anywhere in it (module level or inside functions)."""
    out = set()
    for node in ast.walk(ast.parse(open(path).read())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            # `from jaxskills.objectives import controller` imports that module
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        out |= {n for n in names if n in mods}
    return out


def graph() -> dict:
    mods = modules()
    return {m: imports(p, mods) - {m} for m, p in mods.items()}


def test_no_import_cycle_between_the_package_modules():
    g = graph()
    assert len(g) > 30 and "jaxskills.objectives.presets" in g["jaxskills.train.config"]
    state, cycles = {}, []

    def visit(m, stack):
        state[m] = "open"
        for n in sorted(g[m]):
            if n.startswith(m + "."):  # a package's __init__ importing its own submodules
                continue
            if state.get(n) == "open":
                cycles.append(stack[stack.index(n):] + [n])
            elif n not in state:
                visit(n, stack + [n])
        state[m] = "done"

    for m in sorted(g):
        if m not in state:
            visit(m, [m])
    assert not cycles, "\n".join(" -> ".join(c) for c in cycles)


def test_the_layers_point_one_way():
    g = graph()
    layer = lambda m: (m.split(".") + [""])[1]
    low = [m for m in g if layer(m) in ("envs", "rl", "objectives")]
    bad = sorted((m, n) for m in low for n in g[m] if layer(n) in ("train", "analysis"))
    assert not bad, bad
    assert not [n for n in g["jaxskills.train.trainer"] if n.startswith("jaxskills.analysis")]


def package_graph() -> dict:
    """{subpackage or top-level module: the others it imports}: jaxskills.train, jaxskills.compare, ..."""
    pkg = lambda m: ".".join(m.split(".")[:2])
    out = {}
    for m, ns in graph().items():
        if m == "jaxskills":  # the root's lazy Python API
            continue
        out.setdefault(pkg(m), set()).update(pkg(n) for n in ns if pkg(n) not in (pkg(m), "jaxskills"))
    return out


def test_no_import_cycle_between_the_packages():
    g = package_graph()
    assert {"jaxskills.train", "jaxskills.analysis", "jaxskills.envs"} <= set(g)
    reach = {}

    def below(p):
        if p not in reach:
            reach[p] = set()
            for n in g.get(p, ()):
                reach[p] |= {n} | below(n)
        return reach[p]

    cycles = sorted(p for p in g if p in below(p))
    assert not cycles, {p: sorted(g[p]) for p in cycles}
    low = ("jaxskills.envs", "jaxskills.rl", "jaxskills.objectives")
    assert not [(p, n) for p in low for n in below(p) if n in ("jaxskills.train", "jaxskills.analysis")]
    assert "jaxskills.analysis" not in below("jaxskills.train"), sorted(below("jaxskills.train"))


def test_every_module_imports_on_its_own_in_a_fresh_interpreter():
    """Each module imported first (the others' entries removed from sys.modules before it), so
    an import that only works after some other module has run fails here."""
    code = (
        "import importlib, sys\n"
        "import jax, flax, optax  # third-party, kept loaded\n"
        f"mods = {sorted(modules())!r}\n"
        "bad = []\n"
        "for m in mods:\n"
        "    for k in [k for k in sys.modules if k == 'jaxskills' or k.startswith('jaxskills.')]:\n"
        "        del sys.modules[k]\n"
        "    try:\n"
        "        importlib.import_module(m)\n"
        "    except Exception as e:\n"
        "        bad.append(f'{m}: {type(e).__name__}: {e}')\n"
        "print('\\n'.join(bad) or 'OK')\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600,
                       env={**os.environ, "PYTHONPATH": ROOT, "JAX_PLATFORMS": "cpu"})
    assert r.returncode == 0 and r.stdout.strip().splitlines()[-1] == "OK", r.stdout + r.stderr[-3000:]
