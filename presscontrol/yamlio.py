"""Reading YAML configuration files: the one place that parses them, a leaf module (it imports only
:mod:`presscontrol.errors`), so that ``config``, ``frames`` and the I/O backends can all use it without an
import cycle.

A configuration file comes from outside and is read defensively. :func:`read_yaml` returns a mapping or
raises :class:`~presscontrol.errors.ConfigError` naming the file, where (a key path or a line) and what was
expected; nothing in a file can make it raise anything else, run for long or allocate much:

* the file must be a regular file of at most :data:`MAX_BYTES`, UTF-8 text without NUL bytes;
* nesting deeper than :data:`MAX_DEPTH`, more than :data:`MAX_ALIASES` aliases (``*name``) or more than
  :data:`MAX_NODES` values once the aliases are expanded (a "billion laughs" alias bomb) are refused while the
  document is composed, before anything is built from it; so is an anchor that refers to itself;
* a key given twice in one mapping is refused (YAML parsers otherwise keep the last one silently: a second
  ``safety: {enabled: false}`` would turn the monitors off);
* only the plain YAML types are built (``SafeConstructor``: no ``!!python/...`` tags); a scalar that its tag
  cannot build (``!!float abc``, ``!!bool maybe``) or an integer longer than :data:`MAX_INT_DIGITS` digits
  becomes a :class:`BadScalar`, which validation then refuses with the key path like any wrong value.
"""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path

import yaml

from presscontrol.errors import ConfigError, join_path

#: the largest configuration file read (the shipped press.yaml is about 12 kB)
MAX_BYTES = 1 << 20
#: the deepest nesting of mappings and sequences (the configurations need 5)
MAX_DEPTH = 32
#: the most aliases (``*name``) in one document
MAX_ALIASES = 200
#: the most values in a document counted with every alias expanded (the shipped files have about 1000)
MAX_NODES = 100_000
#: the longest integer literal built (a 64-bit integer has 20 digits)
MAX_INT_DIGITS = 30


class BadScalar:
    """A scalar that YAML could not build as its tag asks (or an absurdly long integer): kept as text so that
    validation names the key, shows the (shortened) text and says what was expected."""

    __slots__ = ("text", "reason")

    def __init__(self, text: str, reason: str):
        self.text = text if len(text) <= 40 else text[:30] + f"...({len(text)} characters)"
        self.reason = reason

    def __repr__(self) -> str:
        return f"{self.text!r} ({self.reason})"


class _Refused(Exception):
    """A problem found while reading: (key path or place, value, expected)."""

    def __init__(self, where: str, value, expected: str):
        super().__init__(where)
        self.problem = (where, value, expected)


def _at(mark) -> str:
    return f"line {mark.line + 1}, column {mark.column + 1}" if mark is not None else "the document"


try:  # libyaml's parser (events only: composing stays in Python, below, where the limits are counted)
    from yaml._yaml import CParser as _Parser
except ImportError:  # pragma: no cover - PyYAML built without libyaml: the pure-Python reader and scanner
    class _Parser(yaml.reader.Reader, yaml.scanner.Scanner, yaml.parser.Parser):
        def __init__(self, stream):
            yaml.reader.Reader.__init__(self, stream)
            yaml.scanner.Scanner.__init__(self)
            yaml.parser.Parser.__init__(self)


class _Loader(yaml.composer.Composer, _Parser, yaml.constructor.SafeConstructor, yaml.resolver.Resolver):
    """A safe loader (SafeConstructor: plain YAML types only) with the limits above, duplicate-key refusal
    and scalar construction that cannot raise. The Python composer is used on purpose (libyaml's composes by
    C recursion, with no depth limit)."""

    def __init__(self, stream):
        _Parser.__init__(self, stream)
        yaml.composer.Composer.__init__(self)
        yaml.constructor.SafeConstructor.__init__(self)
        yaml.resolver.Resolver.__init__(self)
        self._depth = 0
        self._aliases = 0
        self._paths: dict[int, str] = {}

    # ---- composing: depth and alias limits, checked before a node is built
    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                raise _Refused(_at(self.peek_event().start_mark), f"more than {MAX_ALIASES} aliases",
                               f"at most {MAX_ALIASES} aliases (*name) in a configuration file")
            return yaml.composer.Composer.compose_node(self, parent, index)
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise _Refused(_at(self.peek_event().start_mark), f"nesting deeper than {MAX_DEPTH}",
                           f"at most {MAX_DEPTH} levels of nested mappings and sequences")
        try:
            return yaml.composer.Composer.compose_node(self, parent, index)
        finally:
            self._depth -= 1

    # ---- constructing
    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue  # '<<: *base' merges; explicit keys may override merged ones (YAML semantics)
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.get(key)
                except TypeError:
                    continue  # unhashable: the SafeConstructor refuses it below, with its line
                if first is not None:
                    path = join_path(self._paths.get(id(node), ""), key if isinstance(key, (str, int)) else repr(key))
                    raise _Refused(path, f"a second {key!r} at line {key_node.start_mark.line + 1}",
                                   f"each key once per mapping (the first {key!r} is at line {first}; "
                                   "YAML would silently keep the last)")
                seen[key] = key_node.start_mark.line + 1
        return yaml.constructor.SafeConstructor.construct_mapping(self, node, deep)

    def construct_undefined(self, node):
        raise _Refused(self._paths.get(id(node)) or _at(node.start_mark), f"the tag {node.tag}",
                       "a plain YAML value: no tags beyond the standard ones (no !!python/..., no !local tags)")


def _guarded(construct, what: str):
    def build(loader, node):
        try:
            return construct(loader, node)
        except (ValueError, TypeError, KeyError, OverflowError, AttributeError):
            return BadScalar(str(node.value), f"not {what}")
    return build


def _build_int(loader, node):
    text = str(node.value)
    digits = sum(c.isalnum() for c in text)
    if digits > MAX_INT_DIGITS:
        return BadScalar(text, f"an integer of {digits} digits")
    return _guarded(yaml.constructor.SafeConstructor.construct_yaml_int, "an integer")(loader, node)


# YAML 1.2's octal 0o660 as well as YAML 1.1's 0660 (file modes)
_Loader.add_implicit_resolver("tag:yaml.org,2002:int", re.compile(r"^[-+]?0o[0-7_]+$"), list("-+0"))
_Loader.add_constructor(None, _Loader.construct_undefined)
_Loader.add_constructor("tag:yaml.org,2002:int", _build_int)
_Loader.add_constructor("tag:yaml.org,2002:float", _guarded(yaml.constructor.SafeConstructor.construct_yaml_float, "a number"))
_Loader.add_constructor("tag:yaml.org,2002:bool", _guarded(yaml.constructor.SafeConstructor.construct_yaml_bool, "true or false"))
_Loader.add_constructor("tag:yaml.org,2002:timestamp", _guarded(yaml.constructor.SafeConstructor.construct_yaml_timestamp, "a date"))


def _check_graph(root, loader: _Loader) -> None:
    """Count the values with aliases expanded (memoised per node, so linear in the document), refuse a node
    that contains itself, and note each node's key path for the messages of construction."""
    size: dict[int, int] = {}
    active: set[int] = set()
    stack = [(root, "", False)]
    while stack:
        node, path, done = stack.pop()
        nid = id(node)
        if done:
            active.discard(nid)
            n = 1
            if isinstance(node, yaml.SequenceNode):
                n += sum(size[id(c)] for c in node.value)
            elif isinstance(node, yaml.MappingNode):
                n += sum(size[id(k)] + size[id(v)] for k, v in node.value)
            size[nid] = n
            if n > MAX_NODES:
                raise _Refused(path or _at(node.start_mark), f"more than {MAX_NODES} values with the aliases expanded",
                               f"at most {MAX_NODES} values (an alias bomb is refused)")
            continue
        if nid in size:
            continue
        if nid in active:
            raise _Refused(path or _at(node.start_mark), "an anchor that contains itself",
                           "a document without recursive aliases")
        active.add(nid)
        stack.append((node, path, True))
        loader._paths.setdefault(nid, path)
        if isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                key = k.value if isinstance(k, yaml.ScalarNode) else "?"
                stack.append((k, path, False))
                stack.append((v, join_path(path, key), False))
        elif isinstance(node, yaml.SequenceNode):
            for i, c in enumerate(node.value):
                stack.append((c, join_path(path, i), False))


def parse_yaml(text: str, source: str | None = None):
    """The value of one YAML document (None for an empty one), with the limits of this module."""
    loader = None
    try:
        loader = _Loader(text)
        node = loader.get_single_node()
        if node is None:
            return None
        _check_graph(node, loader)
        return loader.construct_document(node)
    except _Refused as exc:
        raise ConfigError([exc.problem], source=source) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        problem = exc.problem or exc.context or "not YAML"
        lines = text.splitlines()
        near = lines[mark.line].strip() if mark is not None and mark.line < len(lines) else "the end of the file"
        raise ConfigError([(f"YAML syntax at {_at(mark)}", near, f"valid YAML ({problem})")], source=source) from None
    except yaml.reader.ReaderError as exc:
        line = text.count("\n", 0, max(0, exc.position)) + 1
        ch = exc.character if isinstance(exc.character, int) else ord(str(exc.character)[:1] or "\0")
        raise ConfigError([(f"line {line}", f"the control character U+{ch:04X}", f"printable text ({exc.reason})")],
                          source=source) from None
    except (yaml.YAMLError, ValueError, TypeError, KeyError, AttributeError, OverflowError, RecursionError) as exc:
        raise ConfigError([("", type(exc).__name__, f"a YAML document this reader can build ({str(exc)[:200]})")],
                          source=source) from None
    finally:
        if loader is not None:
            loader.dispose()


def read_text(path, max_bytes: int = MAX_BYTES) -> str:
    """The text of a configuration file: a regular file of at most max_bytes bytes of UTF-8 (a BOM is
    allowed) without NUL bytes."""
    p = Path(path)
    src = str(p)
    try:
        st = os.stat(p)
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError([("", src, "a regular file (this is a directory, device, socket or pipe)")], source=src)
        if st.st_size > max_bytes:
            raise ConfigError([("", f"{st.st_size} bytes", f"a configuration file of at most {max_bytes} bytes")], source=src)
        with open(p, "rb") as fh:
            data = fh.read((min(st.st_size, max_bytes) if st.st_size else max_bytes) + 1)
    except FileNotFoundError:
        raise ConfigError([("", src, "an existing file")], source=src) from None
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the name
        raise ConfigError([("", src, f"a readable file ({getattr(exc, 'strerror', None) or exc})")], source=src) from None
    if len(data) > max_bytes:
        raise ConfigError([("", f"more than {max_bytes} bytes", f"a configuration file of at most {max_bytes} bytes")], source=src)
    nul = data.find(b"\0")
    if nul >= 0:
        line = data.count(b"\n", 0, nul) + 1
        raise ConfigError([(f"line {line}", f"a NUL byte at offset {nul}", "a text file (this looks binary)")], source=src)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        bad = data[exc.start:exc.start + 4]
        raise ConfigError([(f"line {line}", f"byte 0x{data[exc.start]:02X} at offset {exc.start} ({bad!r})",
                            "UTF-8 text")], source=src) from None


def read_yaml(path) -> dict:
    """Parse a YAML configuration file into a mapping (an empty file gives {}); any problem is a ConfigError
    naming the file."""
    src = str(Path(path))
    data = parse_yaml(read_text(path), source=src)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError([("", data, "a YAML mapping at the top level (key: value lines)")], source=src)
    return data


__all__ = ["BadScalar", "MAX_ALIASES", "MAX_BYTES", "MAX_DEPTH", "MAX_INT_DIGITS", "MAX_NODES", "parse_yaml",
           "read_text", "read_yaml"]
