"""Listen for MAVLink on a UDP port with pymavlink, the MAVLink project's own Python
implementation, and write every message it decodes as one JSON line.

Usage: mavlink_listen.py PORT OUT.jsonl [--idle SECONDS] [--timeout SECONDS]

Prints "listening" once the port is bound. Stops after --idle seconds without a message once
one has come (default 3), or after --timeout seconds in all (default 120). Messages whose CRC
does not check are counted as "bad" (pymavlink returns them as BAD_DATA), never decoded.
"""

import argparse
import json
import sys
import time

from pymavlink import mavutil


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("port", type=int)
    parser.add_argument("out")
    parser.add_argument("--idle", type=float, default=3.0)
    parser.add_argument("--timeout", type=float, default=120.0)
    args = parser.parse_args()
    connection = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{args.port}", dialect="common", robust_parsing=True
    )
    print("listening", flush=True)
    started = time.monotonic()
    last = None
    counts = {"good": 0, "bad": 0}
    with open(args.out, "w") as out:
        while True:
            now = time.monotonic()
            if now - started > args.timeout or (last is not None and now - last > args.idle):
                break
            message = connection.recv_match(blocking=True, timeout=0.2)
            if message is None:
                continue
            last = time.monotonic()
            kind = message.get_type()
            if kind == "BAD_DATA":
                counts["bad"] += 1
                continue
            counts["good"] += 1
            fields = message.to_dict()
            # The frame's first byte: 0xFD for MAVLink 2, 0xFE for MAVLink 1.
            fields["_version"] = 2 if bytes(message.get_msgbuf())[0] == 0xFD else 1
            fields["_sysid"] = message.get_srcSystem()
            fields["_compid"] = message.get_srcComponent()
            out.write(json.dumps(fields) + "\n")
    print(json.dumps(counts), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
