"""Where the plugin's resources are."""
import os

PLUGIN_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STYLES = os.path.join(PLUGIN_DIR, "resources", "styles")
ICON = os.path.join(PLUGIN_DIR, "resources", "icons", "seqadjust.svg")
