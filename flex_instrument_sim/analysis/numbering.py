"""The paper's node numbering: node 1 is the tip, then 3, 5, 7, ... towards the proximal end,
while the model indexes nodes from the proximal end (0) to the tip (n_nodes - 1)."""

from __future__ import annotations

#: Paper numbers of the distal nodes the figures and summaries show.
DISTAL_NODES = (1, 3, 5, 7)


def paper_number(index: int, n_nodes: int) -> int:
    """The paper's number of the node at index (0 = proximal) of n_nodes."""
    if not 0 <= index < n_nodes:
        raise ValueError(f"node index {index} is outside 0..{n_nodes - 1}")
    return 2 * (n_nodes - 1 - index) + 1


def node_index(number: int, n_nodes: int) -> int:
    """The index (0 = proximal) of the node the paper numbers `number` (odd, 1 = tip) of n_nodes."""
    if number % 2 != 1 or not 1 <= number <= 2 * n_nodes - 1:
        raise ValueError(f"paper node {number} is not one of 1, 3, ..., {2 * n_nodes - 1} ({n_nodes} nodes)")
    return n_nodes - 1 - (number - 1) // 2


def node_label(number: int) -> str:
    """'node 3': how the figures name a node by its paper number."""
    return f"node {number}"
