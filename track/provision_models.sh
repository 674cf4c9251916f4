#!/usr/bin/env bash
# Provisions the MediaPipe Hands models for mimic-track into models/ (git-ignored), once:
#   1. pip downloads the pinned mediapipe wheel (no dependencies) and checks its SHA-256;
#   2. the two TFLite models of model complexity 1 are taken out of it and checked;
#   3. a throwaway venv with the pinned converter (tf2onnx + tensorflow-cpu) converts each to ONNX
#      (NHWC input, float32 weights); canonical_onnx.py numbers nodes, tensors and constants in
#      graph order (the converter's own numbering varies), and each file is checked (SHA-256).
# Idempotent: files already present with the pinned hash are kept, nothing is fetched.
# Nothing downloads at run time: `mimic track` only reads models/.
# Respects PYTHON (default python3; the wheels are cp311: Python 3.11) and MIMIC_HAND_MODELS_DIR.
set -euo pipefail
cd "$(dirname "$(readlink -f "$0")")/.."
PY=${PYTHON:-python3}
DEST=${MIMIC_HAND_MODELS_DIR:-models}

MEDIAPIPE_VERSION=0.10.14
MEDIAPIPE_WHEEL=mediapipe-0.10.14-cp311-cp311-manylinux_2_17_x86_64.manylinux2014_x86_64.whl
MEDIAPIPE_WHEEL_SHA256=a807328339e7356fda0bb14df12fedbf1d33bdf81649c5f8666b0026b1cc30b4
# The converter and the packages whose versions decide its output.
CONVERTER=(tf2onnx==1.17.0 tensorflow-cpu==2.22.0 onnx==1.23.2 numpy==2.4.6 protobuf==7.37.0 flatbuffers==26.12.11)
# name, path inside the wheel, SHA-256 of the .tflite, SHA-256 of the converted .onnx
MODELS=(
    "palm_detection_full mediapipe/modules/palm_detection/palm_detection_full.tflite 1b14e9422c6ad006cde6581a46c8b90dd573c07ab7f3934b5589e7cea3f89a54 246e27a07247ac926932337925d4393ff1436c6403addc091f626d9bdc5b6317"
    "hand_landmark_full mediapipe/modules/hand_landmark/hand_landmark_full.tflite 11c272b891e1a99ab034208e23937a8008388cf11ed2a9d776ed3d01d0ba00e3 cde1882c59f74bfc6e80e60100f694e3fcd4f017375ae1b0a37d9ea07ccdeeef"
)

log() { printf '\033[1m[models]\033[0m %s\n' "$*" >&2; }
sha() { sha256sum "$1" | cut -d' ' -f1; }
check() { # file, expected hash
    local got; got=$(sha "$1")
    [ "$got" = "$2" ] || { log "$1: SHA-256 $got, expected $2 (pinned in $0)"; exit 1; }
}

missing=()
for entry in "${MODELS[@]}"; do
    read -r name _ _ onnx_sha <<<"$entry"
    if [ -f "$DEST/$name.onnx" ] && [ "$(sha "$DEST/$name.onnx")" = "$onnx_sha" ]; then
        continue
    fi
    missing+=("$entry")
done
if [ ${#missing[@]} -eq 0 ]; then
    log "models present in $DEST/ (SHA-256 checked): palm_detection_full.onnx hand_landmark_full.onnx"
    exit 0
fi

"$PY" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' || {
    log "needs Python 3.11 (the pinned wheels are cp311); set PYTHON=python3.11"; exit 1; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
log "creating a throwaway venv"
"$PY" -m venv "$work/venv"
log "downloading mediapipe==$MEDIAPIPE_VERSION (the wheel only, no dependencies) with pip"
"$work/venv/bin/pip" download --quiet --no-deps --only-binary=:all: "mediapipe==$MEDIAPIPE_VERSION" -d "$work/wheel"
check "$work/wheel/$MEDIAPIPE_WHEEL" "$MEDIAPIPE_WHEEL_SHA256"
log "installing the converter into the venv: ${CONVERTER[*]}"
"$work/venv/bin/pip" install --quiet --only-binary=:all: "${CONVERTER[@]}"
mkdir -p "$DEST"
for entry in "${missing[@]}"; do
    read -r name inner tflite_sha onnx_sha <<<"$entry"
    "$work/venv/bin/python" -c 'import sys, zipfile; open(sys.argv[3], "wb").write(zipfile.ZipFile(sys.argv[1]).read(sys.argv[2]))' \
        "$work/wheel/$MEDIAPIPE_WHEEL" "$inner" "$work/$name.tflite"
    check "$work/$name.tflite" "$tflite_sha"
    log "converting $name.tflite to ONNX (opset 13)"
    # Relative paths: the converter's output then depends on nothing but its input.
    (cd "$work" && venv/bin/python -m tf2onnx.convert --tflite "$name.tflite" --output "$name.onnx" --opset 13 \
        >"$name.log" 2>&1) || { cat "$work/$name.log" >&2; log "conversion of $name failed"; exit 1; }
    "$work/venv/bin/python" track/canonical_onnx.py "$work/$name.onnx" "$work/$name.canonical.onnx"
    check "$work/$name.canonical.onnx" "$onnx_sha"
    mv "$work/$name.canonical.onnx" "$work/$name.onnx"
    mv "$work/$name.onnx" "$DEST/$name.onnx"
    log "$DEST/$name.onnx ready"
done
