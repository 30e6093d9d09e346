import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# the plugin folder is the package "seqadjust": import it from its parent folder
sys.path.insert(0, ROOT)

_STATUS = {}


def pytest_sessionfinish(session, exitstatus):
    _STATUS["code"] = int(exitstatus)


def pytest_unconfigure(config):
    # QGIS 3.22 can crash in its own teardown at interpreter exit, after every test passed:
    # once QGIS is loaded, leave with pytest's own status (5, no tests, stays a failure).
    if "qgis.core" in sys.modules:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_STATUS.get("code", 1))
