"""The results contract (ledger.contract) and docs/ledger.md say the same."""

from __future__ import annotations

import re
from pathlib import Path

from ledger import contract

LEDGER_DOC = Path(__file__).resolve().parents[1] / "docs" / "ledger.md"
ROW = re.compile(r"^\| `([^`]+)` \| (\w+) \|")


#: the heading of docs/ledger.md's section on tasks.csv, whose table is not the ledger's
COMPLETIONS_SECTION = "## Work completed (`tasks.csv`"


def documented_columns(completions: bool = False) -> list[tuple[str, str]]:
    """(column, type) of every row of docs/ledger.md's ledger column tables (or, with
    ``completions``, of its tasks.csv table), in page order."""
    ledger, _, tasks = LEDGER_DOC.read_text().partition(COMPLETIONS_SECTION)
    text = tasks.split("\n## ")[0] if completions else ledger
    return [m.groups() for m in map(ROW.match, text.splitlines()) if m]


def test_docs_list_the_tasks_csv_columns_in_order_with_their_types():
    expected = [(c, contract.COMPLETION_TYPES[c]) for c in contract.COMPLETION_COLUMNS]
    assert documented_columns(completions=True) == expected
    assert f"`{contract.COMPLETIONS_FILE}`" in LEDGER_DOC.read_text()


def test_docs_list_the_contract_columns_in_order_with_their_types():
    documented = documented_columns()
    fixed = [(name, kind) for name, kind in documented if not contract.is_context_column(name)]
    expected = [
        (c, contract.COLUMN_TYPES[c]) for c in contract.BASE_COLUMNS + contract.TASK_COLUMNS
    ]
    assert fixed == expected


def test_docs_give_the_context_columns_the_contract_prefixes():
    context = [
        (name, kind) for name, kind in documented_columns() if contract.is_context_column(name)
    ]
    assert context == [
        (contract.shared_column("<name>"), "float"),
        (contract.actor_column("<name>"), "float"),
    ]


def test_every_contract_column_has_a_type_and_categories_are_its_text_columns():
    assert set(contract.COLUMN_TYPES) == set(contract.BASE_COLUMNS + contract.TASK_COLUMNS)
    assert set(contract.CATEGORY_COLUMNS) == {
        c for c, kind in contract.COLUMN_TYPES.items() if kind == "str"
    }
    assert set(contract.INT_DTYPES) == {
        c for c, kind in contract.COLUMN_TYPES.items() if kind == "int"
    }


def test_docs_name_the_contract_files():
    text = LEDGER_DOC.read_text()
    for name in (contract.LEDGER_FILE, contract.LEDGER_FILE_GZ, contract.SWEEP_FILE):
        assert f"`{name}`" in text
    for name in (contract.RESOLVED_SCENARIO_FILE, contract.FAILED_RUNS_FILE, contract.SUMMARY_FILE):
        assert name in text
