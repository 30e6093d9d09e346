import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# the plugin folder is the package "seqadjust": import it from its parent folder
sys.path.insert(0, ROOT)
