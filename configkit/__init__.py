"""The project's one configuration loader: TOML -> nested frozen dataclasses, strictly checked.

The bottom layer (standard library and numpy only): perception, robots, planning and mooring all read
their files through it, so every configuration follows the same rules and fails with the same
:class:`ConfigError` (file, dotted key, value, what is allowed; one sentence).

- :func:`setting` declares a field's default and its allowed values (range, choices, length, a path
  that must exist) next to the field.
- :func:`load` / :func:`from_mapping` build a dataclass from a TOML file / a parsed table: unknown keys
  refused, every value type- and range-checked, tables and keys left out keep their defaults.
- :func:`dump` writes a dataclass back as TOML that loads to equal values (``--dump-config``).
- :mod:`configkit.resources` finds the bundled ``config/`` and ``data/`` in a checkout or an installed
  package.
"""

from configkit.errors import ConfigError
from configkit.loader import Checked, check, from_mapping, load, read_toml
from configkit.schema import Spec, setting
from configkit.writer import dump

__all__ = ["Checked", "ConfigError", "Spec", "check", "dump", "from_mapping", "load", "read_toml", "setting"]
