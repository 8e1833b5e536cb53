"""Reading a scenario file as plain YAML data, safely: bounded size, depth and
alias expansion, plain tags only, no duplicate keys; every refusal a ``Problem``
at its line. Also the line of every key path, for the problems found later.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml

from mission.config.paths import dotted
from mission.config.problems import Problem, ScenarioError

# YAML tags a scenario may use: plain data only. Anything else (``!!python/object``,
# custom ``!tags``) is refused before any object is constructed.
_SAFE_TAGS = frozenset(
    f"tag:yaml.org,2002:{t}" for t in ("str", "int", "float", "bool", "null", "map", "seq")
)


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, reading ``1e3`` and ``7e0`` as the numbers they are.

    YAML 1.1 (PyYAML) wants a dot and a signed exponent (``1.0e+3``) and reads
    ``1e3`` as the text '1e3'; YAML 1.2, JSON and every reader of the file take it
    as a number.
    """


_EXPONENT = r"[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9][0-9_]*)[eE][-+]?[0-9]+"
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(f"^{_EXPONENT}$"), list("-+0123456789.")
)


class _Dumper(yaml.SafeDumper):
    """PyYAML's safe dumper, quoting every text this module's reader would not read
    back as that text (``'1e3'``, ``'08'``, ``'0o10'``)."""


_NOT_DECIMAL = (
    r"[-+]?(?:0[0-9_]+|0[xXoObB][0-9a-fA-F_]+|[0-9][0-9_]*(?::[0-5]?[0-9])+(?:\.[0-9_]*)?)"
)
_Dumper.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(f"^{_EXPONENT}$"), list("-+0123456789.")
)
_Dumper.add_implicit_resolver(
    "tag:yaml.org,2002:int", re.compile(f"^{_NOT_DECIMAL}$"), list("-+0123456789")
)


def dump_yaml(
    data: Any, default_flow_style: bool | None = None, allow_unicode: bool = False
) -> str:
    """``data`` as YAML text that ``read_yaml`` reads back as ``data``: a resolved
    scenario file repeats its study."""
    return yaml.dump(
        data,
        Dumper=_Dumper,
        sort_keys=False,
        default_flow_style=default_flow_style,
        allow_unicode=allow_unicode,
    )


# Numbers YAML 1.1 reads in a base other than ten (``010`` is 8, ``0x10`` 16, ``0b101``
# 5, ``1:00`` 60) or not at all (``08`` and ``0o10`` are text): every reader of the
# file would take the digits as decimal, so each form is refused with the number meant.
_PREFIXED = re.compile(r"([-+]?)0([xob])([0-9a-f_]+)", re.IGNORECASE)
_LEADING_ZERO = re.compile(r"([-+]?)0([0-9_]+)")
_BASE_60 = re.compile(r"([-+]?)([0-9][0-9_]*(?::[0-5]?[0-9])+)(\.[0-9_]*)?")
_BASES = {"x": (16, "a hexadecimal"), "o": (8, "an octal"), "b": (2, "a binary")}


def _decimal(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else repr(value)


def read_scalar(text: str) -> Any:
    """One value as a scenario file reads it (``--param alpha=1e-1``): the same
    numbers, the same refusals (ValueError) of numbers not written in decimal."""
    why = number_form_problem(text.strip())
    if why is not None:
        raise ValueError(why)
    return yaml.load(text, Loader=_Loader)  # noqa: S506 - a safe loader


def number_form_problem(text: str) -> str | None:
    """Why a plain (unquoted) scalar is a number written other than in decimal, or None.

    The message shows the decimal number to write (``write 8``), and how to keep
    the text as text (quotes).
    """
    quote = f"or '{text}' in quotes if it is text"
    match = _PREFIXED.fullmatch(text)
    if match:
        sign, letter, digits = match.groups()
        base, kind = _BASES[letter.lower()]
        try:
            value = int(sign + digits.replace("_", ""), base)
        except ValueError:
            return None
        return (
            f"got {text}: {kind} number, {value} in decimal (expected a decimal number: "
            f"write {value}, {quote})"
        )
    match = _LEADING_ZERO.fullmatch(text)
    if match:
        sign, digits = match.groups()
        decimal = int(sign + digits.replace("_", "") or "0")
        if set(digits) <= set("01234567_"):
            octal = int(sign + (digits.replace("_", "") or "0"), 8)
            read = f"YAML 1.1 reads it as the octal number {octal}"
            fix = f"write {decimal} without the leading zero, or {octal} if you meant octal"
            if octal == decimal:
                fix = f"write {decimal} without the leading zero"
        else:
            read = "YAML 1.1 reads it as text"
            fix = f"write {decimal} without the leading zero"
        return f"got {text}: a leading zero, {read} (expected a decimal number: {fix}, {quote})"
    match = _BASE_60.fullmatch(text)
    if match:
        sign, groups, fraction = match.groups()
        value: float = 0
        for part in groups.replace("_", "").split(":"):
            value = value * 60 + int(part)
        if fraction and fraction.replace("_", "") != ".":
            value += float("0" + fraction.replace("_", ""))
        value = -value if sign == "-" else value
        return (
            f"got {text}: a YAML 1.1 base-60 number, read as {_decimal(value)} (expected a "
            f"decimal number: write {_decimal(value)}, {quote})"
        )
    return None


def _scan_nodes(node: yaml.Node, source: str, path: tuple = ()) -> list[Problem]:
    """Unsafe tags, merge keys, duplicate keys and non-decimal numbers anywhere in the
    composed document, all of them."""
    problems: list[Problem] = []
    line = node.start_mark.line + 1
    if node.tag == "tag:yaml.org,2002:merge":
        problems.append(
            Problem(
                source,
                line,
                dotted(path),
                "a YAML merge key '<<:' is not supported (expected each field written out; "
                "an alias *name may stand for a whole value, but blocks are not merged)",
            )
        )
        return problems
    if isinstance(node, yaml.ScalarNode) and node.style is None:
        why = number_form_problem(node.value)
        if why is not None:
            problems.append(Problem(source, line, dotted(path), why))
            return problems
    if node.tag not in _SAFE_TAGS:
        tag = node.tag.replace("tag:yaml.org,2002:", "!!")
        problems.append(
            Problem(
                source,
                line,
                dotted(path),
                f"YAML tag {tag!r} is not allowed (expected plain YAML: mappings, lists, "
                "text, numbers, true/false; tags that build objects are refused)",
            )
        )
        return problems
    if isinstance(node, yaml.MappingNode):
        seen: dict[str, int] = {}
        for key_node, value_node in node.value:
            key = key_node.value
            key_line = key_node.start_mark.line + 1
            if not isinstance(key_node, yaml.ScalarNode):
                problems.append(
                    Problem(
                        source, key_line, dotted(path), "a key is not plain text (expected a name)"
                    )
                )
                continue
            if key_node.tag == "tag:yaml.org,2002:merge":
                problems.extend(_scan_nodes(key_node, source, path))
                continue
            if key in seen:
                problems.append(
                    Problem(
                        source,
                        key_line,
                        dotted((*path, key)),
                        f"key {key!r} appears twice (expected once; first on line {seen[key]})",
                    )
                )
            else:
                seen[key] = key_line
            problems.extend(_scan_nodes(key_node, source, path))
            problems.extend(_scan_nodes(value_node, source, (*path, key)))
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            problems.extend(_scan_nodes(item, source, (*path, i)))
    return problems


def _line_map(node: yaml.Node | None, path: tuple = (), out: dict | None = None) -> dict:
    """Map each key path (tuple of keys / list indices) to its 1-based line."""
    out = {} if out is None else out
    if node is None:
        return out
    out.setdefault(path, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            key = _scalar_key(key_node)
            out[(*path, key)] = key_node.start_mark.line + 1
            _line_map(value_node, (*path, key), out)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _line_map(item, (*path, i), out)
    return out


def _scalar_key(key_node: yaml.Node) -> Any:
    """The key as the loaded mapping will hold it (``1:`` is the int 1, not '1')."""
    if key_node.tag == "tag:yaml.org,2002:str" or not isinstance(key_node, yaml.ScalarNode):
        return key_node.value
    try:
        return yaml.load(key_node.value, Loader=_Loader)  # noqa: S506 - a safe loader
    except yaml.YAMLError:
        return key_node.value


# Limits of a scenario file, far above any real one (the largest shipped is 3 KB):
# a hostile file must fail in well under a second, not hang or exhaust the stack.
MAX_FILE_BYTES = 1_000_000
#: mappings and lists nested deeper than this (the deepest real path has 6 levels)
MAX_DEPTH = 50
#: YAML nodes once every alias is expanded (a 1 KB alias bomb reaches 10^9)
MAX_NODES = 100_000


def _check_structure(text: str, source: str) -> None:
    """Refuse too deep nesting and too many nodes with aliases expanded.

    Reads parser events only: nothing is composed or built, and the parser keeps
    its state on a list, so a 100,000-deep list costs no recursion. An alias counts
    the nodes of its anchor, as every later consumer (line map, loader, validation)
    would walk them.
    """
    depth = 0
    total = 0
    starts: list[tuple[int, str | None]] = []
    sizes: dict[str, int] = {}
    for event in yaml.parse(text, Loader=_Loader):
        line = event.start_mark.line + 1
        if isinstance(event, yaml.CollectionStartEvent):
            depth += 1
            if depth > MAX_DEPTH:
                raise ScenarioError(
                    [
                        Problem(
                            source,
                            line,
                            "",
                            f"mappings and lists nested more than {MAX_DEPTH} deep "
                            f"(expected at most {MAX_DEPTH} levels)",
                        )
                    ]
                )
            starts.append((total, event.anchor))
            total += 1
        elif isinstance(event, yaml.CollectionEndEvent):
            depth -= 1
            begun, anchor = starts.pop()
            if anchor is not None:
                sizes[anchor] = total - begun
        elif isinstance(event, yaml.ScalarEvent):
            total += 1
            if event.anchor is not None:
                sizes[event.anchor] = 1
        elif isinstance(event, yaml.AliasEvent):
            total += sizes.get(event.anchor, 1)
        if total > MAX_NODES:
            raise ScenarioError(
                [
                    Problem(
                        source,
                        line,
                        "",
                        f"more than {MAX_NODES:,} values once aliases (*name) are expanded "
                        f"(expected at most {MAX_NODES:,}; an alias repeats its whole anchor)",
                    )
                ]
            )


def _empty_file(source: str) -> ScenarioError:
    """A file with no mapping in it: no text, only comments, or a bare document."""
    return ScenarioError(
        [
            Problem(
                source,
                None,
                "",
                "file is empty (expected a scenario mapping with at least name and actors)",
            )
        ]
    )


def syntax_hint(problem: str, line: int | None) -> str:
    """What PyYAML's complaint usually means in a scenario file, as a lead-in; or ""."""
    above = f"line {line - 1}" if line and line > 1 else "the line above"
    if problem.startswith("mapping values are not allowed"):
        return (
            "; a 'key:' where a value was expected: this line is indented deeper than the "
            f"key above it, or {above} lacks its ':', or a value holding ': ' needs quotes"
        )
    if problem.startswith("expected <block end>") or problem.startswith(
        "could not find expected ':'"
    ):
        return (
            "; the indentation does not match: indent a key like the other keys of its "
            "block (the same number of spaces), and a list's '- ' items alike"
        )
    if "\\t" in problem:  # PyYAML writes the character as its repr
        return "; a tab: YAML indents with spaces only"
    if problem.startswith("found unexpected end of stream"):
        return "; a quote opened and never closed"
    return ""


def read_yaml(path: Path) -> tuple[Any, dict]:
    source = str(path)
    if not path.exists():
        raise ScenarioError(
            [Problem(source, None, "", "no such file (expected a scenario YAML file)")]
        )
    if path.is_dir():
        raise ScenarioError(
            [Problem(source, None, "", "is a folder (expected a scenario YAML file)")]
        )
    if not path.is_file():
        raise ScenarioError(
            [Problem(source, None, "", "is not a regular file (expected a scenario YAML file)")]
        )
    try:
        # one byte more than allowed tells a file at the limit from a larger one
        with path.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(
            [Problem(source, None, "", f"cannot be read: {exc} (expected UTF-8 text)")]
        ) from None
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(
            [
                Problem(
                    source,
                    None,
                    "",
                    f"is larger than {MAX_FILE_BYTES:,} bytes "
                    f"(expected a scenario file of at most {MAX_FILE_BYTES:,} bytes)",
                )
            ]
        )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            [Problem(source, None, "", f"cannot be read: {exc} (expected UTF-8 text)")]
        ) from None
    if not text.strip() or all(
        not ln.strip() or ln.lstrip().startswith("#") for ln in text.splitlines()
    ):
        raise _empty_file(source)
    try:
        _check_structure(text, source)
        # compose only: builds YAML nodes, never Python objects
        node = yaml.compose(text, Loader=_Loader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark else None
        column = mark.column + 1 if mark else None
        what = exc.problem or "invalid YAML"
        context = ""
        if exc.context and exc.context_mark is not None:
            context = f" ({exc.context}, which starts on line {exc.context_mark.line + 1})"
        hint = syntax_hint(what, line)
        raise ScenarioError(
            [Problem(source, line, "", f"YAML syntax error: {what}{context}{hint}", column)]
        ) from None
    except yaml.YAMLError as exc:
        raise ScenarioError([Problem(source, None, "", f"YAML syntax error: {exc}")]) from None
    if node is None:
        raise _empty_file(source)
    problems = _scan_nodes(node, source)
    if problems:
        raise ScenarioError(problems)
    if not isinstance(node, yaml.MappingNode):
        kind = "a list" if isinstance(node, yaml.SequenceNode) else f"the value {node.value!r}"
        raise ScenarioError(
            [
                Problem(
                    source,
                    node.start_mark.line + 1,
                    "",
                    f"got {kind} (expected a mapping of fields such as name: and actors:)",
                )
            ]
        )
    try:
        data = yaml.load(text, Loader=_Loader)  # noqa: S506 - a safe loader
    except yaml.YAMLError as exc:  # pragma: no cover - compose and scan accepted it
        raise ScenarioError([Problem(source, None, "", f"YAML error: {exc}")]) from None
    return data, _line_map(node)
