# Data block layout for a Siemens S7 PLC; the appliance is the S7 client that
# reads the request bytes and writes the result bytes of this DB.
# The DB must be non-optimised ("Optimized block access" off) and the CPU must
# allow PUT/GET access. S7 is big-endian. Offsets are bytes; bools name a bit.
protocol: s7
db: 100
description: edge appliance, S7 data block
fields:
  # --- PLC requests (the PLC writes): bytes 0-5, never written by the appliance ---
  - {name: trigger, offset: 0, bit: 0, type: bool, access: write,
     description: "TRUE = detect now (rising edge, with a new job_id); FALSE after the answer"}
  - {name: fault_reset, offset: 0, bit: 1, type: bool, access: write,
     description: "rising edge asks a faulted appliance to recover and clears request_error"}
  - {name: job_id, offset: 2, type: uint16, access: write,
     description: "request id 1..65535, new for every trigger; written before trigger"}
  - {name: picked, offset: 4, type: uint16, access: write,
     description: "index of the parcel the robot just removed; back to 0 after picked_ack"}
  # --- appliance status (the appliance writes) ---
  - {name: heartbeat, offset: 6, type: uint16, access: read,
     description: "counts up about twice a second while the appliance's cycle runs; stops when it does not"}
  - {name: state, offset: 8, type: uint16, access: read,
     description: "0 starting, 1 ready, 2 busy, 3 fault"}
  - {name: fault_code, offset: 10, type: uint16, access: read,
     description: "why the appliance is faulted (200-299), 0 when not"}
  - {name: request_error, offset: 12, type: uint16, access: read,
     description: "why the PLC's last request was refused (260-269), 0 when none"}
  - {name: picked_ack, offset: 14, type: uint16, access: read,
     description: "echoes picked once the removal is recorded; 0 after picked returns to 0"}
  # --- result header and block (the appliance writes) ---
  - {name: result_job_id, offset: 16, type: uint16, access: read,
     description: "job_id this result answers; 0 while busy. Valid only while equal to job_id"}
  - {name: result_seq, offset: 18, type: uint16, access: read,
     description: "counts every result written; the same before and after a read = a consistent read"}
  - {name: verdict, offset: 20, type: uint16, access: read,
     description: "0 none/busy, 1 OK, 2 NOK, 3 fault"}
  - {name: reason_code, offset: 22, type: uint16, access: read,
     description: "1 OK, 100-199 NOK reason, 200-299 fault (table of codes)"}
  - {name: reason_parcel, offset: 24, type: uint16, access: read,
     description: "index of the parcel reason_code is about, 0 when none"}
  - {name: parcel_count, offset: 26, type: uint16, access: read,
     description: "slots filled in this result (the rest have status 0)"}
  - {name: cycle_time_ms, offset: 28, type: uint32, access: read, unit: ms,
     description: "time from the trigger to this result"}
  - {name: pallet_id, offset: 32, type: string, length: 32, access: read,
     description: "pallet tag id, ASCII, NUL-padded (Array[0..31] of Char)"}
slots:
  count: 20
  offset: 64
  stride: 20
  fields:
    - {name: index, offset: 0, type: uint16, access: read,
       description: "parcel number in the result (model order, from 1); report it in picked"}
    - {name: status, offset: 2, type: uint16, access: read,
       description: "0 empty, 1 pick (valid pose, verdict OK), 2 found (NOK, not released), 3 missing"}
    - {name: x, offset: 4, type: float32, unit: mm, access: read,
       description: "top-face centre x, robot frame"}
    - {name: y, offset: 8, type: float32, unit: mm, access: read,
       description: "top-face centre y, robot frame"}
    - {name: z, offset: 12, type: float32, unit: mm, access: read,
       description: "top-face height z, robot frame"}
    - {name: yaw, offset: 16, type: float32, unit: deg, access: read,
       description: "parcel x axis against robot x, counter-clockwise from above, (-90, 90]"}
