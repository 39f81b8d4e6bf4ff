#!/usr/bin/python3
"""`cvsid plot`'s script: runs the plotting command of the Python package cvsid
(python/cvsid/plot_command.py, `python3 -m cvsid.plot_command`), so the executable and Python share one
plotting code. Needs only h5py, numpy and matplotlib (not the compiled module).

Usage:
    /usr/bin/python3 scripts/plot.py F.h5 --out DIR
"""
import os
import sys

# The directory holding the package cvsid, relative to this file: the source tree's python/;
# `cmake --install` writes its copy with the installed package's directory (cmake/install.cmake).
PACKAGE_DIR = "../python"

sys.path.insert(0, os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), PACKAGE_DIR)))
from cvsid.plot_command import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
