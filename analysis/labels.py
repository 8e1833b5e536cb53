"""Short, readable labels of sweep cells for figure ticks and report tables, and the
colour (and line style) of every policy label in a figure.

sweep.csv stores list and mapping values as JSON text; printed as they are, a
context list of seven feature names or a nested mapping makes tick labels overlap
and table rows wrap. Each value is labelled in the context of the other cells'
values of the same field, so only what tells the cells apart is shown.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any, Literal

import pandas as pd

from ledger.contract import CELL, N_ACTORS, N_CREW, N_GROUND, N_SUBTASKS, SWEEP_COUNT_COLUMNS

# Columns of sweep.csv (and of the per-cell crossover table) that are not swept fields.
DERIVED_COLUMNS = SWEEP_COUNT_COLUMNS
META_COLUMNS = (
    CELL,
    "crossover",
    "reason",
    "policy_final",
    "reference_final",
    "ratio",
    "ratio_lo",
    "ratio_hi",
)

LABEL_WIDTH = 28
ELLIPSIS = "\u2026"


def parse_value(value: Any) -> Any:
    """A sweep.csv value as Python data: JSON text of a list or mapping is decoded."""
    if isinstance(value, str) and value[:1] in "[{":
        try:
            return json.loads(value)
        except ValueError:
            return value
    if value is None or (isinstance(value, float) and math.isnan(value)):
        # sweep.csv writes a swept null as an empty field, read back as NaN.
        return None
    return value


def truncate(text: str, width: int = LABEL_WIDTH) -> str:
    """`text` cut to `width` characters, the last one an ellipsis when it was cut."""
    return text if len(text) <= width else text[: max(width - 1, 0)] + ELLIPSIS


def _scalar(value: Any) -> str:
    if value is None:
        return "none"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float) and value.is_integer():
        return str(int(value))  # 2.0 reads as 2, as it was most likely written
    if isinstance(value, dict | list | tuple):
        return _compact(value)
    return str(value)


def _compact(value: Any) -> str:
    """A nested value in few characters: `{}` is `default`, pairs are `key=value`."""
    if isinstance(value, dict):
        if not value:
            return "default"
        return ", ".join(f"{k}={_scalar(v)}" for k, v in value.items())
    if isinstance(value, list | tuple):
        return "[]" if not value else "+".join(_scalar(v) for v in value)
    return _scalar(value)


def _hashable(items: Sequence[Any]) -> bool:
    try:
        for item in items:
            hash(item)
    except TypeError:
        return False
    return True


def _list_labels(lists: list[list[Any]]) -> list[str]:
    """Lists labelled by the elements that not every list has (`+proficiency`).

    The elements all lists share are the baseline; the list that has nothing else
    is `base`. Without shared elements each list is shown whole.
    """
    if not all(_hashable(lst) for lst in lists):
        return [_compact(lst) for lst in lists]
    common = set(lists[0]).intersection(*map(set, lists[1:])) if lists else set()
    if not common:
        return [_compact(lst) for lst in lists]
    labels = []
    for lst in lists:
        extra = [_scalar(v) for v in lst if v not in common]
        labels.append("+" + "+".join(extra) if extra else "base")
    return labels


def value_labels(values: Sequence[Any], width: int = LABEL_WIDTH) -> list[str]:
    """One short label per value of one swept field, in the context of the others.

    Scalars print as they are; lists by the elements that differ between cells;
    mappings as compact `key=value` pairs (`{}` as `default`); null as `none`.
    Labels longer than `width` end in an ellipsis.
    """
    parsed = [parse_value(v) for v in values]
    # Only distinct values matter for what differs: a field is repeated once per
    # combination of the other fields.
    distinct: list[Any] = []
    for v in parsed:
        if v not in distinct:
            distinct.append(v)
    lists = [v for v in distinct if isinstance(v, list)]
    by_list: dict[int, str] = {}
    if len(lists) > 1:
        labels = _list_labels(lists)
        # Same elements in another order give the same diff: show those lists whole.
        if len(set(labels)) < len(labels):
            labels = [_compact(lst) for lst in lists]
        by_list = {i: s for i, s in enumerate(labels)}
    out = []
    for v in parsed:
        if isinstance(v, list) and by_list:
            text = by_list[lists.index(v)]
        elif isinstance(v, dict | list):
            text = _compact(v)
        else:
            text = _scalar(v)
        out.append(truncate(text, width))
    return out


def field_name(column: str) -> str:
    """The last part of a dotted field path (`context.actor` -> `actor`)."""
    return column.rsplit(".", 1)[-1]


def label_columns(cells: pd.DataFrame) -> list[str]:
    """Swept field paths that vary, plus as few varying counts as tell the cells apart.

    The counts follow from the swept fields (n_crew + n_ground = n_actors), so a
    count is added only while two cells still share a label.
    """
    skip = set(META_COLUMNS)
    varying = [c for c in cells.columns if c not in skip and _nunique(cells[c]) > 1]
    columns = [c for c in varying if c not in DERIVED_COLUMNS]
    for count in (N_ACTORS, N_SUBTASKS, N_CREW, N_GROUND):
        if columns and not _duplicated(cells, columns):
            break
        if count in varying and _groups(cells, [*columns, count]) > _groups(cells, columns):
            columns.append(count)
    return columns


def _nunique(column: pd.Series) -> int:
    # JSON text compares as text; NaN (a swept null) counts as a value of its own.
    return column.astype(str).nunique()


def _duplicated(cells: pd.DataFrame, columns: list[str]) -> bool:
    return bool(cells[columns].astype(str).duplicated().any())


def _groups(cells: pd.DataFrame, columns: list[str]) -> int:
    """How many distinct labels `columns` give the cells (1 for no columns)."""
    return len(cells[columns].astype(str).drop_duplicates()) if columns else 1


def cell_labels(
    cells: pd.DataFrame,
    columns: list[str] | None = None,
    sep: str = "\n",
    width: int = LABEL_WIDTH,
    names: bool | Literal["scalars"] = True,
) -> list[str]:
    """One label per row of `cells`: the short label of each varying field, joined by `sep`.

    With `names`, each part is prefixed by its field (the last part of its dotted
    path); with "scalars" only fields of plain values are, since a bare number says
    nothing while `proficiency_cap=2` or `+proficiency` already do.
    Without varying fields the cell's folder name is used.
    """
    columns = label_columns(cells) if columns is None else columns
    if not columns:
        return [truncate(str(c), width) for c in cells[CELL]]
    per_column = {c: value_labels(cells[c].tolist(), width) for c in columns}
    named = {
        c: names is True or (names == "scalars" and not _containers(cells[c])) for c in columns
    }
    labels = []
    for i in range(len(cells)):
        parts = [_named(c, per_column[c][i]) if named[c] else per_column[c][i] for c in columns]
        labels.append(sep.join(parts))
    return labels


def _containers(column: pd.Series) -> bool:
    """Whether any value of the column is a list or a mapping (parsed from JSON)."""
    return any(isinstance(parse_value(v), list | dict) for v in column)


def _named(column: str, label: str) -> str:
    # "humans: proficiency_cap=2" reads better than "humans=proficiency_cap=2".
    return f"{field_name(column)}{': ' if '=' in label else '='}{label}"


# --------------------------------------------------------------------------- palette

#: Okabe and Ito's colour-blind-safe palette (their yellow, too pale on white, is
#: replaced by a grey); a colour-vision deficiency keeps these eight apart
PALETTE = (
    "#0072B2",  # blue
    "#E69F00",  # orange
    "#009E73",  # bluish green
    "#D55E00",  # vermilion
    "#CC79A7",  # reddish purple
    "#56B4E9",  # sky blue
    "#000000",  # black
    "#999999",  # grey
)
#: the colour each of the study's policies gets when its label is in a figure, so the
#: figures of different studies agree on them
PREFERRED = {
    "linucb_hybrid": "#0072B2",
    "uninformed_static": "#E69F00",
    "informed_static": "#009E73",
    "klempucb": "#D55E00",
    "linucb_discounted": "#CC79A7",
    "linucb_disjoint": "#56B4E9",
    "oracle": "#000000",
    "random": "#999999",
}
#: after every colour has been used once, labels repeat them with these line styles
LINE_STYLES = ("-", "--", ":", "-.")


def label_styles(labels: Sequence[str]) -> dict[str, tuple[str, str]]:
    """A (colour, line style) per label: distinct pairs whatever the labels are.

    Known policies get their ``PREFERRED`` colour while it is free; every other label
    takes the next unused colour in ``PALETTE`` order; beyond eight labels the colours
    come round again with the next line style. Depends only on ``labels`` (their
    order), so every figure of a study gives a label the same style.
    """
    styles: dict[str, tuple[str, str]] = {}
    used: set[str] = set()
    for label in labels:
        colour = PREFERRED.get(label)
        if colour is not None and colour not in used and label not in styles:
            styles[label] = (colour, LINE_STYLES[0])
            used.add(colour)
    free = [c for c in PALETTE if c not in used]
    k = 0
    for label in labels:
        if label in styles:
            continue
        if free:
            styles[label] = (free.pop(0), LINE_STYLES[0])
            continue
        # every colour taken: cycle through them again with another line style
        round_, index = divmod(k, len(PALETTE))
        styles[label] = (PALETTE[index], LINE_STYLES[(round_ + 1) % len(LINE_STYLES)])
        k += 1
    return styles
