"""Avalanches and time lapses: the public name of :mod:`comparison.stats.avalanches`.

``comparison.avalanches`` is the same module object as ``comparison.stats.avalanches`` (an
alias, not a copy), so every name, private ones included, works under both.
"""
import sys

from comparison.stats import avalanches as _avalanches

sys.modules[__name__] = _avalanches
