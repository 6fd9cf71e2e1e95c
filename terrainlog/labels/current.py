"""Resolving label events into the current label of each segment.

The events table is append-only; a segment's label is decided by a resolution rule over its
events. Every rule takes the latest event (by time, then event id) among the origins it
admits; an event with a null label clears the segment.

| rule        | admits                                | use |
|-------------|---------------------------------------|-----|
| `latest`    | human, review and source events       | training (default): no model guesses |
| `human`     | human and review events               | a strictly hand-labelled set |
| `any`       | every event, models included          | what the labelling UI shows |

A `review` event is a reviewer's decision on a segment people labelled differently: being the
latest event when it is made, it decides the label under every rule, over the people's events
before it; a person's later event decides again (and reopens the disagreement when it differs
from the review: `terrainlog.labels.agreement.disagreements`).
"""

from __future__ import annotations

import pyarrow as pa
import pyarrow.compute as pc

__all__ = ["DECIDING", "RULES", "resolve"]

RULES = ("latest", "human", "any")
# The origins each rule admits (`any`: every origin, models included).
DECIDING = {"latest": ("human", "review", "source"), "human": ("human", "review")}


def _admitted(events: pa.Table, rule: str) -> pa.Table:
    origin = events.column("origin")
    if rule in DECIDING:
        return events.filter(pc.is_in(origin, value_set=pa.array(DECIDING[rule])))
    if rule == "any":
        return events
    raise ValueError(f"unknown label rule {rule!r}; expected one of: {', '.join(RULES)}")


def resolve(events: pa.Table, rule: str = "latest") -> pa.Table:
    """One row per segment that has a current label: the deciding event's columns.

    Segments whose deciding event clears the label are left out.
    """
    chosen = _admitted(events, rule)
    if chosen.num_rows == 0:
        return chosen
    order = chosen.sort_by(
        [("segment_id", "ascending"), ("time", "descending"), ("event_id", "descending")]
    )
    segment = order.column("segment_id").to_numpy(zero_copy_only=False)
    first = [0] + [i for i in range(1, len(segment)) if segment[i] != segment[i - 1]]
    latest = order.take(pa.array(first, pa.int64()))
    return latest.filter(pc.is_valid(latest.column("label")))
