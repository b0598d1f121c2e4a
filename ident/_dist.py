"""The name ident is installed under, for the install hints in error messages.

The distribution (``pyproject.toml``'s ``[project] name``) is ``ident-sysid``; the
package and the command are ``ident``. Every ``pip install`` hint for an extra is
built here, so the name is written once. Imports nothing (``import ident`` stays
cheap).
"""

from __future__ import annotations

__all__ = ["DISTRIBUTION", "install_hint"]

#: The distribution ident is published and installed as (``pip install ident-sysid``).
DISTRIBUTION = "ident-sysid"


def install_hint(extra: str) -> str:
    """The command that installs ident with one of its extras.

    Parameters
    ----------
    extra : str
        An extra of ``pyproject.toml`` (``parquet``, ``ros``, ...).

    Returns
    -------
    str
        e.g. ``pip install 'ident-sysid[parquet]'``.
    """
    return f"pip install '{DISTRIBUTION}[{extra}]'"
