"""The engine never imports QGIS (it must run in any Python with numpy/scipy/pyproj)."""
import subprocess
import sys
import os

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_engine_imports_without_qgis():
    code = ("import sys, pkgutil, importlib; sys.path.insert(0, %r)\n"
            "import engine\n"
            "for m in pkgutil.iter_modules(engine.__path__): importlib.import_module('engine.' + m.name)\n"
            "assert not any(k == 'qgis' or k.startswith('qgis.') for k in sys.modules), 'qgis imported'\n"
            % ROOT)
    subprocess.run([sys.executable, "-c", code], check=True)
