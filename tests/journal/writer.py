"""A service-like process that journals cycles until it is killed (for the crash test).

python writer.py STATE_DIR CYCLES.pickle    record the cycles (CycleRecords the test
                                            made) round and round forever, printing
                                            each number once record() has returned
"""

from __future__ import annotations

import pickle
import sys
from pathlib import Path

from edge.journal import Journal, JournalConfig

if __name__ == "__main__":
    state = Path(sys.argv[1])
    with Journal(JournalConfig(keep_ok_frames_every=1), state) as journal:
        records = pickle.loads(Path(sys.argv[2]).read_bytes())
        print("ready", flush=True)
        k = 0
        while True:  # ends by SIGKILL; the parent bounds the time
            print(journal.record(records[k % len(records)]), flush=True)
            k += 1
