"""A run log written as a ROS 2 bag by an independent writer, the rosbags library: its IMU as
sensor_msgs/msg/Imu, its frames as mono8 sensor_msgs/msg/Image, its camera as
sensor_msgs/msg/CameraInfo (plumb_bob), its barometer (where it has one) as
sensor_msgs/msg/FluidPressure (the standard atmosphere's static pressure of each pressure
altitude), header stamps the log's nanoseconds.

    python log_to_rosbag.py LOG BAG mcap|sqlite3
"""

import csv
import sys
from pathlib import Path

import numpy as np
from PIL import Image as PilImage
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from ruamel.yaml import YAML


def static_pressure_pa(pressure_altitude_m):
    """ICAO standard atmosphere, troposphere (below 11 km)."""
    exponent = 9.80665 * 0.0289644 / (8.314462618 * 0.0065)
    return 101325.0 * (1.0 - 0.0065 * pressure_altitude_m / 288.15) ** exponent


def main(log, bag, storage):
    log = Path(log)
    store = get_typestore(Stores.ROS2_HUMBLE)
    t = store.types
    Header = t["std_msgs/msg/Header"]
    TimeMsg = t["builtin_interfaces/msg/Time"]
    Imu = t["sensor_msgs/msg/Imu"]
    Image = t["sensor_msgs/msg/Image"]
    CameraInfo = t["sensor_msgs/msg/CameraInfo"]
    RegionOfInterest = t["sensor_msgs/msg/RegionOfInterest"]
    Quaternion = t["geometry_msgs/msg/Quaternion"]
    Vector3 = t["geometry_msgs/msg/Vector3"]
    FluidPressure = t["sensor_msgs/msg/FluidPressure"]

    def head(t_ns, frame_id):
        return Header(stamp=TimeMsg(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000), frame_id=frame_id)

    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    camera = YAML(typ="safe").load((log / "cam0/sensor.yaml").read_text())
    fu, fv, cu, cv = camera["intrinsics"]
    width, height = camera["resolution"]
    distortion = list(camera["distortion_coefficients"]) + [0.0] * (5 - len(camera["distortion_coefficients"]))
    with Writer(bag, version=9, storage_plugin=plugin) as writer:
        imu_conn = writer.add_connection("/imu0", Imu.__msgtype__, typestore=store)
        image_conn = writer.add_connection("/cam0/image_raw", Image.__msgtype__, typestore=store)
        info_conn = writer.add_connection("/cam0/camera_info", CameraInfo.__msgtype__, typestore=store)
        zeros = np.zeros(9, dtype=np.float64)
        unknown = zeros.copy()
        unknown[0] = -1.0
        messages = []
        with open(log / "imu0/data.csv") as f:
            for row in csv.reader(f):
                if row[0].startswith("#"):
                    continue
                t_ns = int(row[0])
                w = [float(v) for v in row[1:4]]
                a = [float(v) for v in row[4:7]]
                msg = Imu(
                    header=head(t_ns, "imu0"),
                    orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=unknown,
                    angular_velocity=Vector3(x=w[0], y=w[1], z=w[2]),
                    angular_velocity_covariance=zeros,
                    linear_acceleration=Vector3(x=a[0], y=a[1], z=a[2]),
                    linear_acceleration_covariance=zeros,
                )
                messages.append((t_ns, imu_conn, store.serialize_cdr(msg, Imu.__msgtype__)))
        with open(log / "cam0/data.csv") as f:
            for row in csv.reader(f):
                if row[0].startswith("#"):
                    continue
                t_ns = int(row[0])
                pixels = np.asarray(PilImage.open(log / "cam0/data" / row[1]).convert("L"), dtype=np.uint8)
                rows, cols = pixels.shape
                image = Image(
                    header=head(t_ns, "cam0"),
                    height=rows,
                    width=cols,
                    encoding="mono8",
                    is_bigendian=0,
                    step=cols,
                    data=pixels.reshape(-1),
                )
                messages.append((t_ns, image_conn, store.serialize_cdr(image, Image.__msgtype__)))
                info = CameraInfo(
                    header=head(t_ns, "cam0"),
                    height=height,
                    width=width,
                    distortion_model="plumb_bob",
                    d=np.array(distortion, dtype=np.float64),
                    k=np.array([fu, 0.0, cu, 0.0, fv, cv, 0.0, 0.0, 1.0]),
                    r=np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
                    p=np.array([fu, 0.0, cu, 0.0, 0.0, fv, cv, 0.0, 0.0, 0.0, 1.0, 0.0]),
                    binning_x=0,
                    binning_y=0,
                    roi=RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
                )
                messages.append((t_ns, info_conn, store.serialize_cdr(info, CameraInfo.__msgtype__)))
        if (log / "baro0/data.csv").exists():
            baro_conn = writer.add_connection("/baro0", FluidPressure.__msgtype__, typestore=store)
            with open(log / "baro0/data.csv") as f:
                for row in csv.reader(f):
                    if row[0].startswith("#"):
                        continue
                    t_ns = int(row[0])
                    msg = FluidPressure(
                        header=head(t_ns, "baro0"),
                        fluid_pressure=static_pressure_pa(float(row[1])),
                        variance=0.0,
                    )
                    messages.append((t_ns, baro_conn, store.serialize_cdr(msg, FluidPressure.__msgtype__)))
        # A recorder logs in arrival order; here, by stamp.
        messages.sort(key=lambda m: m[0])
        for t_ns, conn, data in messages:
            writer.write(conn, t_ns, data)


if __name__ == "__main__":
    main(*sys.argv[1:4])
