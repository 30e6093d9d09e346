"""The engine never imports QGIS (it must run in any Python with numpy/scipy/pyproj), and its
stage packages depend on each other one way."""
import ast
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_engine_imports_without_qgis():
    code = ("import sys, pkgutil, importlib; sys.path.insert(0, %r)\n"
            "import engine\n"
            "names = [m.name for m in pkgutil.walk_packages(engine.__path__, 'engine.')]\n"
            "assert len(names) > 40, names\n"
            "for name in names: importlib.import_module(name)\n"
            "assert not any(k == 'qgis' or k.startswith('qgis.') for k in sys.modules), 'qgis imported'\n"
            % ROOT)
    subprocess.run([sys.executable, "-c", code], check=True)


# each stage may import only the stages before it (and the top-level errors and simulate)
ORDER = ["geometry", "problem", "linearize", "reduced", "marginals", "network", "solve", "files",
         "quality", "sequential"]


def _imported_packages(path):
    """The engine packages a module imports, from its relative imports (function-level ones too)."""
    tree = ast.parse(open(path).read())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 2 and node.module:
            out.add(node.module.split(".")[0])
        elif isinstance(node, ast.ImportFrom) and node.level == 1 and node.module and "." in node.module:
            out.add(node.module.split(".")[0])     # from a top-level module: .pkg.module
    return out


def test_stage_packages_depend_one_way():
    engine = os.path.join(ROOT, "engine")
    packages = sorted(d for d in os.listdir(engine) if os.path.isfile(os.path.join(engine, d, "__init__.py")))
    assert sorted(ORDER) == packages, "a new stage package must take its place in ORDER"
    backward = []
    for pkg in packages:
        for name in os.listdir(os.path.join(engine, pkg)):
            if name.endswith(".py"):
                for dep in _imported_packages(os.path.join(engine, pkg, name)) - {pkg}:
                    if dep in ORDER and ORDER.index(dep) > ORDER.index(pkg):
                        backward.append(f"{pkg}/{name} imports {dep}")
    assert backward == []
