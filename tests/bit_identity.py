"""Bit-for-bit fingerprint of the regression scenarios, a tool for a refactor on one machine.

Every float of ``tests/scenarios.py``'s scenarios as ``float.hex()`` and every stream (observations,
rewards, ratio trajectories) as a SHA-256 digest of its bytes. Exact bits are a property of one
machine (numba compiles for the host CPU; numpy, OpenBLAS and glibc's libm pick kernels by CPU), so
nothing here is committed: record before a change that must not move any number, compare after it,
on the same machine::

    python tests/bit_identity.py --record runs/bit_identity.json   # before
    python tests/bit_identity.py --compare runs/bit_identity.json  # after: every scenario bit-identical?

The committed, portable comparison is ``tests/test_reference_values.py`` (within a tolerance).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from scenarios import compare, exact_values, run_scenarios


def main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] not in ("--record", "--compare"):
        print("usage: python tests/bit_identity.py --record FILE | --compare FILE", file=sys.stderr)
        return 2
    mode, file = argv[0], Path(argv[1])
    fp = exact_values(run_scenarios())
    if mode == "--record":
        file.parent.mkdir(parents=True, exist_ok=True)
        file.write_text(json.dumps(fp, indent=1, sort_keys=True) + "\n")
        print(f"recorded {len(fp)} scenarios to {file} (compare on this machine only)")
        return 0
    d = compare(fp, json.loads(file.read_text()), rel=0.0, abs_=0.0)
    print("\n".join(d) if d else f"all {len(fp)} scenarios bit-identical to {file}")
    return 1 if d else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
