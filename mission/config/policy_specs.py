"""Policies a scenario runs: a registry name, a label and constructor parameters,
checked against the registry at load; and the check that a warm-start prior
ledger fits the scenario that names it.
"""

from __future__ import annotations

import difflib
import inspect
import stat
from pathlib import Path
from typing import TYPE_CHECKING

from pydantic import model_validator

from mission.config.strict import FieldIssues, Name, NamedSpec, check_name, described

if TYPE_CHECKING:
    from mission.config.scenario import Scenario


class PolicySpec(NamedSpec):
    """A policy by registry name, an optional label, and constructor parameters."""

    name: str = described("the policy's registry name ('mission-sim policies' lists them)")
    label: Name | None = described(
        "the name the ledger holds (default: the registry name); lets one "
        "policy run twice with different parameters",
        default=None,
    )

    @model_validator(mode="after")
    def _known(self) -> PolicySpec:
        from policies import registry

        known = registry.names()
        try:
            cls = registry.get(self.name)
        except registry.UnknownPolicyError:
            near = difflib.get_close_matches(self.name, known, n=1)
            hint = f"did you mean {near[0]!r}? " if near else ""
            raise FieldIssues(
                [
                    (
                        ("name",),
                        f"unknown policy {self.name!r} ({hint}known: {', '.join(known)}; "
                        "a policy of your own: mission-sim --import MODULE, or an installed "
                        "entry point, see examples/policy_plugin)",
                    )
                ]
            ) from None
        issues: list[tuple[tuple, str]] = []
        if self.label is None:
            # the registry name is then the label the ledger holds
            try:
                check_name(self.name)
            except ValueError as exc:
                issues.append((("name",), f"{exc} (give this policy a 'label')"))
        accepted = registry.constructor_parameters(cls)
        issues.extend(registry.check_parameters(cls, self.params))
        for key in self.params:
            if key not in accepted:
                near = difflib.get_close_matches(key, list(accepted), n=1)
                hint = f"did you mean {near[0]!r}? " if near else ""
                issues.append(
                    (
                        (key,),
                        f"policy {self.name!r} takes no parameter {key!r} "
                        f"({hint}it takes: {', '.join(accepted) or 'none'})",
                    )
                )
        for key, default in accepted.items():
            if default is inspect.Parameter.empty and key not in self.params:
                issues.append(((), f"policy {self.name!r} needs parameter {key!r} (none given)"))
        if not issues:
            # build it once now, so that a value the constructor rejects is reported
            # here and not as a failed run in every worker
            try:
                registry.make(self.name, self.params)
            except Exception as exc:  # noqa: BLE001 - any constructor complaint is bad input
                issues.append(
                    (
                        (),
                        f"policy {self.name!r} rejected its parameters: {exc} "
                        f"(parameters: {', '.join(accepted) or 'none'})",
                    )
                )
        if issues:
            raise FieldIssues(issues)
        return self


def default_policies() -> list[PolicySpec]:
    return [
        PolicySpec(name=n)
        for n in ("random", "uninformed_static", "informed_static", "linucb_hybrid", "klempucb")
    ]


# (path, size, mtime) -> (columns, actors, subtasks): each worker validates the
# resolved scenario again, and a prior ledger may be large
_PRIOR_CACHE: dict[tuple, tuple[tuple[str, ...], frozenset, frozenset]] = {}


def _prior_contents(path: Path) -> tuple[tuple[str, ...], frozenset, frozenset]:
    import pandas as pd

    from ledger.contract import ACTOR, SUBTASK, is_parquet

    stat = path.stat()
    key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
    if key not in _PRIOR_CACHE and is_parquet(path):
        from ledger import parquet

        columns = tuple(parquet.read_schema(path).names)
        names = [c for c in (ACTOR, SUBTASK) if c in columns]
        table = parquet.read_table(path, columns=names).to_pandas() if names else {}
        _PRIOR_CACHE[key] = (
            columns,
            frozenset(table[ACTOR].astype(str).unique()) if ACTOR in names else frozenset(),
            frozenset(table[SUBTASK].astype(str).unique()) if SUBTASK in names else frozenset(),
        )
    if key not in _PRIOR_CACHE:
        header = pd.read_csv(path, nrows=0)
        columns = tuple(header.columns)
        actors: set[str] = set()
        subtasks: set[str] = set()
        if {ACTOR, SUBTASK} <= set(columns):
            chunks = pd.read_csv(
                path,
                usecols=[ACTOR, SUBTASK],
                dtype=str,
                keep_default_na=False,
                chunksize=1_000_000,
            )
            for chunk in chunks:
                actors.update(chunk[ACTOR].unique())
                subtasks.update(chunk[SUBTASK].unique())
        _PRIOR_CACHE[key] = (columns, frozenset(actors), frozenset(subtasks))
    return _PRIOR_CACHE[key]


def special_file_kind(path: Path) -> str:
    """What an existing path that is neither a regular file nor a folder is, in words."""
    mode = path.stat().st_mode
    for test, kind in (
        (stat.S_ISFIFO, "a named pipe (FIFO)"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return kind
    return "a special file"


def prior_problem(prior: str, s: Scenario) -> str | None:
    """Why the ledger ``prior`` cannot warm-start a policy of ``s``, or None.

    The warm start (``policies.warmstart``) needs the file, its columns ``subtask``,
    ``actor``, ``observed_reward``, ``z_*`` and ``x_*`` of this scenario's context,
    and only actors and subtask types this scenario has.
    """
    # here, not at the top: the contract's package brings in pandas, which validating
    # a scenario without a prior does not need
    from ledger.contract import PRIOR_COLUMNS, actor_column, is_parquet, shared_column

    path = Path(prior)
    expected = (
        "expected a mission-sim ledger such as results/NAME/ledger.csv, ledger.csv.gz "
        "or ledger.parquet"
    )
    if not path.is_file() and not (is_parquet(path) and path.is_dir()):
        if path.is_dir():
            what = "is a folder"
        elif path.exists():
            what = f"is {special_file_kind(path)}, not a ledger file or folder"
        else:
            what = "no such file"
        return f"{what} ({expected}; a relative path is read from the current folder)"
    try:
        columns, actors, subtasks = _prior_contents(path)
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        kind = "Parquet" if is_parquet(path) else "CSV"
        return f"cannot be read as {kind}: {reason} ({expected})"
    needed = [
        *PRIOR_COLUMNS,
        *(shared_column(f) for f in s.context.shared),
        *(actor_column(f) for f in s.context.actor),
    ]
    missing = [c for c in needed if c not in columns]
    if missing:
        return (
            f"lacks the column(s) {', '.join(missing)} "
            f"({expected} written with this scenario's context features)"
        )
    for what, found, known in (
        ("actor", actors, s.actor_names),
        ("subtask type", subtasks, s.subtask_names),
    ):
        unknown = sorted(found - set(known))
        if unknown:
            shown = ", ".join(map(repr, unknown[:5])) + (" ..." if len(unknown) > 5 else "")
            return (
                f"names {what}(s) {shown} that this scenario does not have "
                f"(expected a ledger of this scenario's {what}s: {', '.join(known)})"
            )
    return None
