#!/usr/bin/env bash
# Install the system packages VANSPR builds and tests against, when they are missing.
# On a machine that has them all it does nothing (and needs no network).
#
#   OpenCV    only the modules the `opencv` crate links: core, imgproc, features2d, calib3d, flann,
#             video (pyramidal Lucas-Kanade tracking), dnn (which the crate's video bindings need)
#             and videoio (frames from MP4 and MKV files, through FFmpeg)
#   clang     libclang, which the opencv crate's binding generator needs
#   GDAL/PROJ raster and CRS I/O for vworld; proj-data carries the geoid grids (EGM96, EGM2008)
#   Vulkan    Mesa's software driver (lavapipe), so headless rendering runs without a GPU
#   strace    the hostile-input tests check that nothing outside a log or a manifest's sources
#             is opened
#   SQLite    rosbag2's sqlite3 storage, which vanspr import rosbag reads
#   FFmpeg    the command-line encoder the video-import tests write their videos with
#   gpsd      the GNSS daemon and its clients (gpspipe), which the live tests point at vanspr's NMEA
#   Python    a virtual environment, build/python, with the independent readers and writers the
#             import and live tests check against (scripts/python-requirements.txt: pyulog,
#             rosbags, mcap, pymavlink)
set -euo pipefail

packages=(
  pkg-config clang libclang-dev
  libopencv-core-dev libopencv-imgproc-dev libopencv-features2d-dev libopencv-calib3d-dev libopencv-flann-dev
  libopencv-video-dev libopencv-dnn-dev libopencv-videoio-dev
  libgdal-dev gdal-bin libproj-dev proj-data proj-bin
  mesa-vulkan-drivers libvulkan1 vulkan-tools
  strace
  python3 python3-venv
  libsqlite3-dev
  ffmpeg
  gpsd gpsd-clients
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if ! command -v cargo >/dev/null 2>&1; then
  echo "setup: cargo not found; install the Rust toolchain (rustup) first" >&2
  exit 1
fi

if [ ${#missing[@]} -ne 0 ]; then
  echo "setup: installing ${missing[*]}"
  sudo=""
  if [ "$(id -u)" -ne 0 ]; then sudo="sudo"; fi
  export DEBIAN_FRONTEND=noninteractive
  $sudo apt-get update -qq
  $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

# The venv is made anew when its requirements change; Debian's own python3, not whichever a
# shell's PATH finds first.
venv=build/python
requirements=scripts/python-requirements.txt
if ! cmp -s "$requirements" "$venv/requirements.txt"; then
  echo "setup: creating $venv from $requirements"
  rm -rf "$venv"
  /usr/bin/python3 -m venv "$venv"
  "$venv/bin/pip" install -q --disable-pip-version-check -r "$requirements"
  cp "$requirements" "$venv/requirements.txt"
fi
