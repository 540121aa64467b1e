"""Reading YAML configuration files with numbers as people write them.

PyYAML follows YAML 1.1, where ``1e-5`` (no dot) is the *string* "1e-5", so ``lr: 1e-3`` in a
recipe would be refused as "expected float". This loader adds YAML 1.2's float pattern to the
safe loader, so ``1e-5``, ``1E+3`` and ``.5`` are floats as well; everything else is safe_load's.
"""

from __future__ import annotations

import re
from typing import Any

import yaml

_FLOAT_12 = re.compile(
    r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+][0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""",
    re.X,
)


class _Loader(yaml.SafeLoader):
    """safe_load's loader with YAML 1.2 floats (a class of its own: the resolver is per class)."""


_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_12, list("-+0123456789."))


def load_yaml(text: str) -> Any:
    """``yaml.safe_load(text)``, except that ``1e-5``-style numbers are floats."""
    return yaml.load(text, Loader=_Loader)  # a SafeLoader subclass: safe
