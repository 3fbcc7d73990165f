"""Journal cycles while the kernel refuses to grow files beyond a size (RLIMIT_FSIZE),
as on a full disk. For the failure tests.

python fullwriter.py STATE_DIR LIMIT_BYTES CYCLES.pickle
    records one NOK cycle, then with the limit set tries another and prints the
    JournalError's message (or "recorded N"), then lifts the limit, prints what
    is in the frames folder, records again and prints its number.
"""

from __future__ import annotations

import pickle
import resource
import signal
import sys
from pathlib import Path

from edge.errors import JournalError
from edge.journal import Journal, JournalConfig

if __name__ == "__main__":
    state, limit = Path(sys.argv[1]), int(sys.argv[2])
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write beyond the limit fails with EFBIG
    records = pickle.loads(Path(sys.argv[3]).read_bytes())  # three NOK cycles
    with Journal(JournalConfig(), state) as journal:
        journal.record(records[0])
        soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, hard))
        try:
            print(f"recorded {journal.record(records[1])}", flush=True)
        except JournalError as err:
            print(f"error {err}", flush=True)
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        print("frames " + " ".join(sorted(p.name for p in (state / "frames").iterdir())))
        print(f"count {journal.count()}", flush=True)
        print(f"recorded {journal.record(records[2])}", flush=True)
