"""Send a run log's IMU rows as MAVLink 2 HIGHRES_IMU messages over UDP with pymavlink, the
MAVLink project's own Python implementation, at the log's own pace, as an autopilot would;
a HEARTBEAT as an autopilot once a second.

Usage: mavlink_send_imu.py LOG PORT            send LOG/imu0/data.csv to 127.0.0.1:PORT
           [--jump-after N]                    every stamp after row N 5 s later
           [--heartbeats-only SECONDS]         only HEARTBEATs, for that long
       mavlink_send_imu.py LOG --round-only    rewrite LOG/imu0/data.csv as the messages
                                               carry it: each value rounded to float32

HIGHRES_IMU's time_usec is each row's stamp in microseconds (the stamps must be whole
microseconds); its fields are float32, so a log flown beside the live run must hold the
float32 values to fly to the same solution.
"""

import argparse
import csv
import struct
import sys
import time

from pymavlink.dialects.v20 import common as mavlink2

# HIGHRES_IMU_UPDATED_XACC | YACC | ZACC | XGYRO | YGYRO | ZGYRO
UPDATED_ACC_AND_GYRO = 0x3F


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", float(x)))[0]


def read_rows(path):
    with open(path) as f:
        lines = [l for l in f if not l.startswith("#") and l.strip()]
    rows = []
    for r in csv.reader(lines):
        t_ns = int(r[0])
        if t_ns % 1000:
            raise SystemExit(f"{path}: stamp {t_ns} ns is not a whole microsecond")
        rows.append((t_ns, [float(v) for v in r[1:7]]))
    return rows


def round_only(log: str) -> None:
    path = f"{log}/imu0/data.csv"
    with open(path) as f:
        header = [l for l in f if l.startswith("#")]
    rows = read_rows(path)
    with open(path, "w") as f:
        f.writelines(header)
        for t_ns, values in rows:
            f.write(",".join([str(t_ns)] + [repr(f32(v)) for v in values]) + "\n")


def send(log: str, port: int, jump_after: int, heartbeats_only: float) -> None:
    rows = read_rows(f"{log}/imu0/data.csv")
    # Each row is sent at its own stamp's pace; a jump moves the stamps only, as a rebooted
    # autopilot's clock does.
    jump_ns = [5_000_000_000 if jump_after and i >= jump_after else 0 for i in range(len(rows))]
    link = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    import socket

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    target = ("127.0.0.1", port)
    start = time.monotonic()
    t0 = rows[0][0]
    next_heartbeat = 0.0
    if heartbeats_only:
        while time.monotonic() - start < heartbeats_only:
            heartbeat = link.heartbeat_encode(
                mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, mavlink2.MAV_STATE_ACTIVE
            )
            sock.sendto(heartbeat.pack(link), target)
            time.sleep(0.2)
        return
    for (t_ns, (wx, wy, wz, ax, ay, az)), jump in zip(rows, jump_ns):
        due = start + (t_ns - t0) * 1e-9
        wait = due - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        if time.monotonic() >= next_heartbeat:
            heartbeat = link.heartbeat_encode(
                mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, mavlink2.MAV_STATE_ACTIVE
            )
            sock.sendto(heartbeat.pack(link), target)
            next_heartbeat = time.monotonic() + 1.0
        message = link.highres_imu_encode(
            (t_ns + jump) // 1000, ax, ay, az, wx, wy, wz, 0, 0, 0, 0, 0, 0, 0, UPDATED_ACC_AND_GYRO
        )
        sock.sendto(message.pack(link), target)


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("log")
    parser.add_argument("port", type=int, nargs="?")
    parser.add_argument("--round-only", action="store_true")
    parser.add_argument("--jump-after", type=int, default=0, help="stamps 5 s later after this row")
    parser.add_argument("--heartbeats-only", type=float, default=0.0, help="send only HEARTBEAT, this many seconds")
    args = parser.parse_args()
    if args.round_only:
        round_only(args.log)
    else:
        send(args.log, args.port, args.jump_after, args.heartbeats_only)
    return 0


if __name__ == "__main__":
    sys.exit(main())
