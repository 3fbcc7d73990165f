"""A service-like process that journals cycles until it is killed (for the crash test).

python writer.py STATE_DIR      record NOK cycles with frames forever, printing each
                                number once record() has returned
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # for tests.journal.common

from edge.journal import Journal, JournalConfig
from tests.journal.common import cycle

if __name__ == "__main__":
    state = Path(sys.argv[1])
    with Journal(JournalConfig(keep_ok_frames_every=1), state) as journal:
        kinds = ("NOK", "OK", "FAULT_EARLY", "FAULT")
        records = [cycle(kind, k) for k, kind in enumerate(kinds)]  # built before "ready"
        print("ready", flush=True)
        k = 0
        while True:  # ends by SIGKILL; the parent bounds the time
            print(journal.record(records[k % len(records)]), flush=True)
            k += 1
