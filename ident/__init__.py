"""ident: system identification for first-order motion.

read -> smooth -> segment -> fit -> derive -> validate -> report.
"""

__version__ = "0.1.0"

from ident.pipeline import identify  # noqa: E402

__all__ = ["__version__", "identify"]
