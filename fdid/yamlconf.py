"""Reading YAML configuration files with numbers as people write them.

PyYAML follows YAML 1.1, where a float needs a dot and its exponent a sign, so ``lr: 1e-3`` in a
recipe was the *string* "1e-3" and refused as "expected float". This loader adds what YAML 1.2
also reads as a float, an exponent without a dot or without a sign (``1e-5``, ``1E3``,
``2.5e3``), to the safe loader; everything else is safe_load's.
"""

from __future__ import annotations

import re
from typing import Any

import yaml

_EXPONENT = re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$")


class _Loader(yaml.SafeLoader):
    """safe_load's loader, and those floats (a class of its own: the resolver is per class)."""


_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _EXPONENT, list("-+0123456789"))


def load_yaml(text: str) -> Any:
    """``yaml.safe_load(text)``, except that ``1e-5``-style numbers are floats."""
    return yaml.load(text, Loader=_Loader)  # a SafeLoader subclass: safe
