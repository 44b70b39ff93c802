"""The rows of the PPAD paper's ablation tables as config overrides.

Each row sets every switch its table varies, so the base config's own values of those switches
do not matter (a user override of one of them is refused, `rows_of`):

- Table 4 (component study): PPAD (iterative module vs the one-shot VAD-like head), key-object
  attention, the confidence-aware collision loss, the noisy-trajectory branch; rows 1-7 in the
  paper's order.
- Table 5 (interactions), in the setting of Table 4 row 5 (key-object attention and the
  CA collision loss on, no noisy branch): EA only, EA + Map, EA + Map + BEV; and one row not in
  the paper, all three without the agent-agent self-attention this implementation adds to
  the prediction process (the paper's text names agent interactions without an equation).
- Table 6 (interaction iterations), in the full setting of Table 4 row 7: 2, 3 and 6
  iterations (3, 2 and 1 waypoints per iteration).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["TABLES", "AblationRow", "rows_of"]

_PP = "model.ppad.prediction_planning"
_INTER = f"{_PP}.interactions"


@dataclass(frozen=True)
class AblationRow:
    """One row: number (the paper's row number, or the row's place in its table); label: what
    the first column says; marks: the table's switch columns, in order (True = on); overrides:
    the `dotted.key=value` config overrides that make the row; in_paper: False for a row this
    project adds."""

    number: int
    label: str
    marks: tuple[bool, ...]
    overrides: tuple[str, ...]
    in_paper: bool = True

    @property
    def key(self) -> str:
        """Directory-safe id, e.g. `row3`."""
        return f"row{self.number}"


def _table4_row(number: int, ppad: bool, koa: bool, ca: bool, noisy: bool) -> AblationRow:
    overrides = (
        f"model.ppad.planner={'iterative' if ppad else 'one_shot'}",
        f"{_PP}.key_object_attention={str(koa).lower()}",
        f"model.ppad.planning_loss.use_ca_collision={str(ca).lower()}",
        f"model.ppad.noisy_trajectory.enabled={str(noisy).lower()}",
    )
    return AblationRow(number, str(number), (ppad, koa, ca, noisy), overrides)


_ROW5 = _table4_row(5, True, True, True, False).overrides
_ROW7 = _table4_row(7, True, True, True, True).overrides


def _table5_row(number: int, map_: bool, bev: bool, agent: bool = True) -> AblationRow:
    inter = (
        f"{_INTER}.ego_agent=true",
        f"{_INTER}.map={str(map_).lower()}",
        f"{_INTER}.bev={str(bev).lower()}",
        f"{_INTER}.agent_agent={str(agent).lower()}",
    )
    label = "+".join(n for n, on in (("EA", True), ("Map", map_), ("BEV", bev)) if on)
    if not agent:
        label += ", no agent-agent"
    return AblationRow(number, label, (True, map_, bev), (*_ROW5, *inter), in_paper=agent)


def _table6_row(number: int, iterations: int) -> AblationRow:
    label = f"{iterations} (every {3.0 / iterations:.1f} s)"
    overrides = (*_ROW7, f"{_PP}.num_iterations={iterations}")
    return AblationRow(number, label, (), overrides)


TABLES: dict[int, tuple[tuple[str, ...], tuple[AblationRow, ...]]] = {
    4: (
        ("PPAD", "Key Objects Attn.", "L_CA-Col", "Noisy Traj."),
        (
            _table4_row(1, False, False, False, False),
            _table4_row(2, True, False, False, False),
            _table4_row(3, True, True, False, False),
            _table4_row(4, True, False, True, True),
            _table4_row(5, True, True, True, False),
            _table4_row(6, True, True, False, True),
            _table4_row(7, True, True, True, True),
        ),
    ),
    5: (
        ("EA", "Map", "BEV"),
        (
            _table5_row(1, False, False),
            _table5_row(2, True, False),
            _table5_row(3, True, True),
            _table5_row(4, True, True, agent=False),
        ),
    ),
    6: (
        (),
        (_table6_row(1, 2), _table6_row(2, 3), _table6_row(3, 6)),
    ),
}


def rows_of(table: int, user_overrides: tuple[str, ...] = ()) -> tuple[AblationRow, ...]:
    """The rows of `table` (4, 5 or 6). ValueError for another table, or when a user override
    sets a key the table's rows set (the rows would silently undo it)."""
    if table not in TABLES:
        raise ValueError(f"--table must be one of {sorted(TABLES)}, got {table}")
    rows = TABLES[table][1]
    owned = {o.partition("=")[0] for row in rows for o in row.overrides}
    for item in user_overrides:
        key = item.partition("=")[0].strip()
        if key in owned:
            raise ValueError(f"override '{item}': Table {table}'s rows set '{key}' themselves")
    return rows
