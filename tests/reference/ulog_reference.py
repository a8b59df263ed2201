"""What pyulog, PX4's own ULog reader, decodes from a ULog: the reference the import tests
compare `vanspr import ulog` against. Writes JSON to standard output; floats are written in
their shortest round-trip form, so float32 values widened to float64 compare exactly."""

import json
import sys

import numpy as np
import pyulog


def column(data, name):
    return [float(v) for v in data[name]]


def main(path):
    log = pyulog.ULog(path)
    out = {"dropouts": len(log.dropouts), "dropout_ms": int(sum(d.duration for d in log.dropouts))}
    sensor = log.get_dataset("sensor_combined").data
    out["imu"] = {
        "timestamp_us": [int(t) for t in sensor["timestamp"]],
        "gyro": [column(sensor, f"gyro_rad[{i}]") for i in range(3)],
        "accel": [column(sensor, f"accelerometer_m_s2[{i}]") for i in range(3)],
    }
    names = {d.name for d in log.data_list}
    if "vehicle_air_data" in names:
        air = log.get_dataset("vehicle_air_data").data
        stamps, first = np.unique(air["timestamp_sample"], return_index=True)
        out["baro"] = {
            "timestamp_us": [int(t) for t in stamps],
            "baro_alt_meter": [float(air["baro_alt_meter"][i]) for i in first],
            "baro_pressure_pa": [float(air["baro_pressure_pa"][i]) for i in first],
        }
    if "vehicle_global_position" in names:
        g = log.get_dataset("vehicle_global_position").data
        out["global_position"] = {
            "timestamp_sample_us": [int(t) for t in g["timestamp_sample"]],
            "lat": column(g, "lat"),
            "lon": column(g, "lon"),
            "alt_ellipsoid": column(g, "alt_ellipsoid"),
        }
    out["start_us"] = int(log.start_timestamp)
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1])
