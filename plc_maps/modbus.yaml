# Register map of the edge appliance as a Modbus TCP server.
# Holding registers only (function codes 3 read, 6/16 write, 23 read/write).
# Addresses are 0-based protocol addresses (mbpoll: add -0, or add 1).
protocol: modbus
unit_id: 1
word_order: big   # 32-bit values: high word at the lower address (mbpoll -B)
description: edge appliance, Modbus TCP
fields:
  # --- appliance status (the appliance writes, the PLC reads) ---
  - {name: heartbeat, address: 0, type: uint16, access: read,
     description: "counts up about twice a second while the appliance's cycle runs; stops when it does not"}
  - {name: state, address: 1, type: uint16, access: read,
     description: "0 starting, 1 ready, 2 busy, 3 fault"}
  - {name: fault_code, address: 2, type: uint16, access: read,
     description: "why the appliance is faulted (200-299), 0 when not"}
  - {name: request_error, address: 3, type: uint16, access: read,
     description: "why the PLC's last request was refused (260-269), 0 when none"}
  - {name: picked_ack, address: 4, type: uint16, access: read,
     description: "echoes picked once the removal is recorded; 0 after picked returns to 0"}
  # --- PLC requests (the PLC writes) ---
  - {name: trigger, address: 10, type: bool, access: write,
     description: "1 = detect now (rising edge, with a new job_id); back to 0 after the answer"}
  - {name: job_id, address: 11, type: uint16, access: write,
     description: "request id 1..65535, new for every trigger; written before trigger"}
  - {name: picked, address: 12, type: uint16, access: write,
     description: "index of the parcel the robot just removed; back to 0 after picked_ack"}
  - {name: fault_reset, address: 13, type: bool, access: write,
     description: "rising edge asks a faulted appliance to recover and clears request_error"}
  # --- result header and block (the appliance writes) ---
  - {name: result_job_id, address: 20, type: uint16, access: read,
     description: "job_id this result answers; 0 while busy. Valid only while equal to job_id"}
  - {name: result_seq, address: 21, type: uint16, access: read,
     description: "counts every result written; the same before and after a read = a consistent read"}
  - {name: verdict, address: 22, type: uint16, access: read,
     description: "0 none/busy, 1 OK, 2 NOK, 3 fault"}
  - {name: reason_code, address: 23, type: uint16, access: read,
     description: "1 OK, 100-199 NOK reason, 200-299 fault (table of codes)"}
  - {name: reason_parcel, address: 24, type: uint16, access: read,
     description: "index of the parcel reason_code is about, 0 when none"}
  - {name: parcel_count, address: 25, type: uint16, access: read,
     description: "slots filled in this result (the rest have status 0)"}
  - {name: cycle_time_ms, address: 26, type: uint32, access: read, unit: ms,
     description: "time from the trigger to this result"}
  - {name: pallet_id, address: 28, type: string, length: 32, access: read,
     description: "pallet tag id, ASCII, NUL-padded, 2 characters per register, first in the high byte"}
slots:
  count: 20
  address: 50
  stride: 10
  fields:
    - {name: index, offset: 0, type: uint16, access: read,
       description: "parcel number in the result (model order, from 1); report it in picked"}
    - {name: status, offset: 1, type: uint16, access: read,
       description: "0 empty, 1 pick (valid pose, verdict OK), 2 found (NOK, not released), 3 missing"}
    - {name: x, offset: 2, type: int32, scale: 0.1, unit: mm, access: read,
       description: "top-face centre x, robot frame"}
    - {name: y, offset: 4, type: int32, scale: 0.1, unit: mm, access: read,
       description: "top-face centre y, robot frame"}
    - {name: z, offset: 6, type: int32, scale: 0.1, unit: mm, access: read,
       description: "top-face height z, robot frame"}
    - {name: yaw, offset: 8, type: int32, scale: 0.01, unit: deg, access: read,
       description: "parcel x axis against robot x, counter-clockwise from above, (-90, 90]"}
