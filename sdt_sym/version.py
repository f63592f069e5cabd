"""What the installed package is: its version, in one place (read by pyproject.toml and every writer of a
manifest), and the optional parts it may be installed without (pyproject.toml's extras).

Loading a model file and calling generated code need numpy only.  The generator (SymPy,
CasADi, Jinja2, the URDF reader: ``sdt-sym[gen]``), the controller design
(python-control, IPOPT: ``sdt-sym[control]``) and the plots (matplotlib: ``sdt-sym[report]``)
are imported only where they are used, after :func:`require` has checked that they are
there.
"""
from __future__ import annotations

import importlib.util

__version__ = "0.1.0"

__all__ = ["MissingExtra", "__version__", "require"]


class MissingExtra(ModuleNotFoundError, ValueError):
    """A package of an optional part is not installed; the message names the extra to install.

    Also a :class:`ValueError`, so that the command line reports it like a bad option:
    one line, exit 2.
    """


def require(extra: str, *modules: str, needed_for: str) -> None:
    """Raise :class:`MissingExtra` unless every top-level module in ``modules`` can be imported.

    ``extra`` is the pyproject.toml extra that installs them (``gen``, ``control``,
    ``report``); ``needed_for`` says what needs them (``"generating code"``).
    """
    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if missing:
        what, verb = ("the package", "is") if len(missing) == 1 else ("the packages", "are")
        raise MissingExtra(f"{needed_for} needs {what} {', '.join(missing)}, which {verb} not installed: "
                           f"install sdt-sym[{extra}] (pip install 'sdt-sym[{extra}]')", name=missing[0])
