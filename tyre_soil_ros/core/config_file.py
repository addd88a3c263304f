"""Reading the package's own YAML description files (vehicles, routes) with errors that name
the file and the key, the way the soil library (``core/profiles.py``) does.

:func:`read_document` opens and parses a file; :class:`Section` reads one mapping of it:
every key is checked once (required, type, range), an unknown key is an error, and every
message starts with ``<file>: <where>: key '<key>'``. The errors are
:class:`ConfigFileError`, a :class:`~tyre_soil_ros.core.errors.ProfileError` (so every
caller that reports a bad soil library reports a bad vehicle or route file the same way).
"""

import math

import yaml

from .errors import ProfileError

# libyaml's safe loader when PyYAML has it, as core/profiles.py.
_SAFE_LOADER = getattr(yaml, 'CSafeLoader', yaml.SafeLoader)


class ConfigFileError(ProfileError):
    """A vehicle or route file, or one of its entries, is invalid (names file and key)."""


def read_document(path, what):
    """The top-level mapping of the YAML file ``path`` (``what``: 'vehicle file', ...)."""
    try:
        with open(path, encoding='utf-8') as stream:
            document = yaml.load(stream, Loader=_SAFE_LOADER)
    except OSError as exc:
        raise ConfigFileError(f'{path}: cannot read {what} ({exc.strerror})') from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        at = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        raise ConfigFileError(f'{path}: not valid YAML{at}: '
                              f'{getattr(exc, "problem", exc)}') from None
    if not isinstance(document, dict):
        raise ConfigFileError(f'{path}: expected a top-level mapping ({what})')
    return document


class Section:
    """One mapping of a file: ``path`` (the file), ``where`` ('' for the top level,
    'axles[1]' ...), ``allowed`` (every key it may hold)."""

    def __init__(self, mapping, path, where, allowed):
        self.path, self.where = path, where
        prefix = f'{path}: {where}' if where else f'{path}'
        self.prefix = prefix
        if not isinstance(mapping, dict):
            raise ConfigFileError(f'{prefix}: expected a mapping of keys, got '
                                  f'{type(mapping).__name__}')
        self.mapping = mapping
        unknown = sorted(set(map(str, mapping)) - set(allowed))
        if unknown:
            raise ConfigFileError(f'{prefix}: unknown key {unknown[0]!r}; expected keys '
                                  + ', '.join(allowed))

    def error(self, key, text):
        """A ConfigFileError for ``key``."""
        return ConfigFileError(f'{self.prefix}: key {key!r}: {text}')

    def has(self, key):
        """True when the key is present."""
        return key in self.mapping

    def raw(self, key, default=None, required=True):
        """The value as written (ConfigFileError if missing and required)."""
        if key not in self.mapping:
            if required:
                raise ConfigFileError(f'{self.prefix}: missing key {key!r}')
            return default
        return self.mapping[key]

    def number(self, key, low=None, high=None, *, low_open=False, default=None,
               required=True):
        """A finite number in [low, high] (open ends if asked) as float."""
        if key not in self.mapping and not required:
            return default
        value = self.raw(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f'must be a number, got {type(value).__name__} ({value!r})')
        value = float(value)
        if not math.isfinite(value):
            raise self.error(key, f'{value} is not finite')
        if low is not None and (value <= low if low_open else value < low):
            raise self.error(key, f'{value:g} is out of range; expected '
                                  f'{"> " if low_open else ">= "}{low:g}')
        if high is not None and value > high:
            raise self.error(key, f'{value:g} is out of range; expected <= {high:g}')
        return value

    def text(self, key, choices=None, default=None, required=True):
        """A string (one of ``choices`` if given)."""
        if key not in self.mapping and not required:
            return default
        value = self.raw(key)
        if not isinstance(value, str):
            raise self.error(key, f'must be text, got {type(value).__name__} ({value!r})')
        if choices is not None and value not in choices:
            raise self.error(key, f'{value!r} is not one of ' + ', '.join(choices))
        return value

    def sequence(self, key, min_length=1):
        """A non-empty list."""
        value = self.raw(key)
        if not isinstance(value, list) or len(value) < min_length:
            raise self.error(key, f'must be a list of at least {min_length} entr'
                                  f'{"y" if min_length == 1 else "ies"}, got {value!r}')
        return value

    def child(self, key, allowed, index=None):
        """The Section of a nested mapping (``key`` or ``key[index]``)."""
        value = self.raw(key) if index is None else self.raw(key)[index]
        name = key if index is None else f'{key}[{index}]'
        where = f'{self.where}.{name}' if self.where else name
        return Section(value, self.path, where, allowed)
