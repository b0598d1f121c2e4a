"""ident: system identification for first-order motion.

read -> smooth -> segment -> fit -> derive -> validate -> report.
"""

__version__ = "0.1.0"
