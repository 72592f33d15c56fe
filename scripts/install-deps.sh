#!/usr/bin/env bash
# Installs every Debian package omnid needs to build, test, train and demo. Idempotent: it only
# calls apt-get when something is missing, so rerunning it is cheap.
set -euo pipefail

packages=(
  # build
  build-essential cmake pkg-config git clang-format
  # server and clients
  libgrpc++-dev protobuf-compiler-grpc libprotobuf-dev protobuf-compiler
  libeigen3-dev libopencv-dev libyaml-cpp-dev prometheus-cpp-dev nlohmann-json3-dev
  libsqlite3-dev libgtest-dev libgmock-dev libcli11-dev libssl-dev openssl libpqxx-dev
  # simulator
  libmujoco-dev libqhull-dev libosmesa6-dev libegl-dev libhdf5-dev
  # training and the Python client
  python3-torch python3-numpy python3-h5py python3-matplotlib python3-tqdm python3-yaml
  python3-grpcio python3-protobuf python3-pytest libopenblas0-pthread
  # TorchScript experts (plugins/torchscript: libtorch) and the LeRobot importer (torchvision ResNets)
  libtorch-dev python3-torchvision
  # a fleet (tests/python/test_fleet.py, test_prometheus.py): real database, balancer, metrics
  postgresql haproxy prometheus
  # fuzzing and sanitizers (scripts/fuzz.sh: libFuzzer, ASan, UBSan)
  clang libclang-rt-dev
  # the status pages' browser test (tests/python/test_status_pages.py: headless Chromium)
  chromium
  # tools the scripts use
  curl procps
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install-deps: all ${#packages[@]} packages present"
  exit 0
fi

echo "install-deps: installing ${missing[*]}"
SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq "${missing[@]}"
