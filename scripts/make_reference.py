"""Write the reference telemetry that pins the pipeline's results (tests/data/, compared by
tests/integration/test_regression.py), from the cases in tests/support/reference.py. Regenerate
only when a change of results is meant; from the checkout's root:

    python -m scripts.make_reference          # all cases (the real one needs ../shared/data)
"""

from __future__ import annotations

import sys

from lanetrack.outputs.telemetry import write_records
from tests.support.reference import CASES, REFERENCE_DIR, reference_path


def main() -> int:
    for case, (needs, records) in CASES.items():
        if needs is not None and not needs.exists():
            print(f"skipped {case}: {needs} not found", file=sys.stderr)
            continue
        REFERENCE_DIR.mkdir(parents=True, exist_ok=True)
        write_records(reference_path(case), records())
        print(f"wrote {reference_path(case)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
