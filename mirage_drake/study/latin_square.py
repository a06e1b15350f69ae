"""Counterbalanced condition orders for a within-subjects study.

A balanced Latin square (Williams, Aust J Sci Res 1949): every condition appears once in each
position, and for an even number of conditions every condition follows every other exactly
once, so first-order carry-over effects are balanced too. Participant p gets row p mod n: with
16 participants and 4 conditions each row is used four times.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["BalancedLatinSquare", "ConditionOrder"]


def BalancedLatinSquare(conditions: Sequence[str]) -> list[list[str]]:
    """The rows of a Williams design over ``conditions`` (n rows for even n, 2n for odd n:
    an odd square needs its mirror image to balance carry-over)."""
    n = len(conditions)
    if n < 1 or len(set(conditions)) != n:
        raise ValueError(f"Need distinct conditions, got {list(conditions)}.")
    # First row 0, 1, n-1, 2, n-2, ...; each later row adds 1 modulo n.
    first, low, high = [0], 1, n - 1
    while len(first) < n:
        first.append(low)
        low += 1
        if len(first) < n:
            first.append(high)
            high -= 1
    rows = [[conditions[(c + r) % n] for c in first] for r in range(n)]
    if n % 2:
        rows += [list(reversed(row)) for row in rows]
    return rows


def ConditionOrder(conditions: Sequence[str], participant: int) -> list[str]:
    """The order participant ``participant`` (numbered from 1) runs the conditions in."""
    rows = BalancedLatinSquare(conditions)
    return rows[(participant - 1) % len(rows)]
