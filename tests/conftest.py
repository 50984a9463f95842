"""pytest set-up shared by every rigsync test: paths, and the helpers in tests/rigtest.py on sys.path."""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
