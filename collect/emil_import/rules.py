"""The rule of EMIL's ``check_data_integrity.py`` that ``collect.sample.checks`` does not
apply (its other rules are the project's own and are applied from there): the touch
sensor's stamp must change from row to row, repeating at most ``MAX_TOUCH_REPEATS`` times
per CSV and at most ``MAX_TOUCH_REPEATS_IN_A_ROW`` times in a row.

As in the recorder (pandas, where an empty field is NaN and NaN equals nothing), a row
without a touch reading never counts as a repeat. The recorder compared only the run at the
end of the file with the in-a-row limit; here every run is.
"""
from __future__ import annotations

from collect.sample.checks import Failure
from collect.sample.synced_csv import SyncedData

MAX_TOUCH_REPEATS = 5
MAX_TOUCH_REPEATS_IN_A_ROW = 2
TOUCH_RULE = "touch_repeat"
TOUCH_RULE_TEXT = (f"the touch stamp repeats at most {MAX_TOUCH_REPEATS} times per CSV and at most "
                   f"{MAX_TOUCH_REPEATS_IN_A_ROW} times in a row")


def touch_failures(sample_id: str, cameras: dict[str, SyncedData]) -> list[Failure]:
    """The touch-stamp failures of one sample's synced CSVs (camera -> rows)."""
    out = []
    for camera, data in cameras.items():
        repeats, run, longest, last = 0, 0, 0, None
        for stamp in data.touch_isotime:
            if stamp and stamp == last:
                repeats += 1
                run += 1
                longest = max(longest, run)
            else:
                run = 0
            last = stamp
        if repeats > MAX_TOUCH_REPEATS:
            out.append(Failure(sample_id, TOUCH_RULE, f"{camera}: the touch stamp repeats {repeats} times, "
                                                      f"at most {MAX_TOUCH_REPEATS} allowed"))
        elif longest > MAX_TOUCH_REPEATS_IN_A_ROW:
            out.append(Failure(sample_id, TOUCH_RULE, f"{camera}: the touch stamp repeats {longest} times in a "
                                                      f"row, at most {MAX_TOUCH_REPEATS_IN_A_ROW} allowed"))
    return out
