#!/usr/bin/env bash
# Install the edge appliance on a Debian/Ubuntu cabinet PC (see docs/install.md).
#
#   sudo deploy/install.sh [--dry-run] [--now] [--udev] [--config FILE] [--root DIR] [--no-apt]
#
# What it does, each step only when needed (running it again changes nothing that is in place):
#   1. apt packages: python3, venv, and what systemd-python builds against (libsystemd-dev, pkg-config, gcc)
#   2. the system user and group `edge` (no login, home /var/lib/edge)
#   3. a virtualenv in /opt/edge/venv with this source tree installed as edge[systemd]
#   4. the shipped data beside it: /opt/edge/plc_maps, /opt/edge/docs, /opt/edge/deploy
#   5. /etc/edge/cell.yaml from configs/cell.yaml (or --config FILE) -- only if there is none yet:
#      an existing configuration is never overwritten
#   6. the unit /etc/systemd/system/edge.service, daemon-reload, enable (--now: also (re)start)
#   7. with --udev: the reader's udev rule /etc/udev/rules.d/99-edge-rfid.rules (never overwritten)
#
# --dry-run prints every action and changes nothing. --root DIR installs into DIR as if it were
# / (an image being built, or a test): apt, the user and daemon-reload are skipped there and the
# unit is enabled with `systemctl --root`.
set -euo pipefail

ARGS=("$@")
SRC="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DRY_RUN=0
START_NOW=0
WITH_UDEV=0
WITH_APT=1
ROOT=""
CONFIG_SRC="$SRC/configs/cell.yaml"
APT_PACKAGES=(python3 python3-venv python3-dev gcc pkg-config libsystemd-dev)
MIN_PYTHON="3.11"

usage() {
    sed -n '2,20p' "$0" | sed 's/^# \{0,1\}//'
}

die() {
    echo "install.sh: error: $*" >&2
    exit 2
}

while (($#)); do
    case "$1" in
        --dry-run) DRY_RUN=1 ;;
        --now) START_NOW=1 ;;
        --udev) WITH_UDEV=1 ;;
        --no-apt) WITH_APT=0 ;;
        --config)
            (($# >= 2)) || die "--config needs a file"
            CONFIG_SRC="$2"
            shift
            ;;
        --root)
            (($# >= 2)) || die "--root needs a directory"
            ROOT="${2%/}"
            shift
            ;;
        -h | --help)
            usage
            exit 0
            ;;
        *) die "unknown option '$1' (try --help)" ;;
    esac
    shift
done

OPT="$ROOT/opt/edge"
VENV="$OPT/venv"
ETC="$ROOT/etc/edge"
UNIT="$ROOT/etc/systemd/system/edge.service"
UDEV_RULE="$ROOT/etc/udev/rules.d/99-edge-rfid.rules"

# Print a command; run it unless this is a dry run.
run() {
    echo "+ $*"
    if ((!DRY_RUN)); then
        "$@"
    fi
}

note() {
    echo "= $*"
}

# ---------------------------------------------------------------- checks

[[ -f "$SRC/pyproject.toml" && -d "$SRC/edge" ]] || die "$SRC is not an edge source tree"
[[ -f "$SRC/deploy/edge.service" ]] || die "$SRC/deploy/edge.service is missing"
[[ -f "$CONFIG_SRC" ]] || die "configuration $CONFIG_SRC not found (give one with --config FILE)"
if [[ -n "$ROOT" && ! -d "$ROOT" ]]; then
    die "--root $ROOT is not a directory"
fi
if ((!DRY_RUN)) && [[ -z "$ROOT" ]] && ((EUID != 0)); then
    die "run as root (sudo $0 ${ARGS[*]}), or try --dry-run"
fi

# ---------------------------------------------------------------- 1. apt packages

if [[ -n "$ROOT" ]]; then
    note "apt packages: skipped (--root)"
elif ((!WITH_APT)); then
    note "apt packages: skipped (--no-apt)"
else
    missing=()
    for pkg in "${APT_PACKAGES[@]}"; do
        if ! dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed"; then
            missing+=("$pkg")
        fi
    done
    if ((${#missing[@]})); then
        run env DEBIAN_FRONTEND=noninteractive apt-get update -qq
        run env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}"
    else
        note "apt packages: all there (${APT_PACKAGES[*]})"
    fi
fi

PYTHON="$(command -v python3 || true)"
if [[ -z "$PYTHON" ]]; then
    ((DRY_RUN)) || die "python3 not found"
    PYTHON=python3
elif ! "$PYTHON" -c "import sys; sys.exit(sys.version_info < (${MIN_PYTHON/./, }))"; then
    die "$PYTHON is $("$PYTHON" -V 2>&1); edge needs Python $MIN_PYTHON or newer"
fi

# ---------------------------------------------------------------- 2. user

if [[ -n "$ROOT" ]]; then
    note "user edge: skipped (--root)"
elif getent passwd edge >/dev/null; then
    note "user edge: exists"
else
    run useradd --system --user-group --home-dir /var/lib/edge --no-create-home \
        --shell /usr/sbin/nologin --comment "edge appliance" edge
fi

# ---------------------------------------------------------------- 3. venv and package

if [[ -x "$VENV/bin/python" ]]; then
    note "venv $VENV: exists"
else
    run mkdir -p "$OPT"
    run "$PYTHON" -m venv "$VENV"
fi
run "$VENV/bin/python" -m pip install --quiet --upgrade pip
# Not editable: the installed appliance must not depend on this checkout staying where it is.
run "$VENV/bin/python" -m pip install --quiet --upgrade "${SRC}[systemd]"

# ---------------------------------------------------------------- 4. shipped data

for dir in plc_maps docs; do
    if [[ -d "$SRC/$dir" ]]; then
        run mkdir -p "$OPT/$dir"
        run cp -R "$SRC/$dir/." "$OPT/$dir/"
    fi
done
run mkdir -p "$OPT/deploy"
run cp "$SRC/deploy/edge.service" "$SRC/deploy/99-edge-rfid.rules" "$OPT/deploy/"

# ---------------------------------------------------------------- 5. configuration

run mkdir -p "$ETC"
if [[ -e "$ETC/cell.yaml" ]]; then
    note "configuration $ETC/cell.yaml: exists, kept as it is"
elif [[ -n "$ROOT" ]]; then
    run install -m 0640 "$CONFIG_SRC" "$ETC/cell.yaml"
else
    # Readable by the service, writable by root only.
    run install -m 0640 -o root -g edge "$CONFIG_SRC" "$ETC/cell.yaml"
fi

# ---------------------------------------------------------------- 6. unit

run mkdir -p "$(dirname "$UNIT")"
if [[ -f "$UNIT" ]] && cmp -s "$SRC/deploy/edge.service" "$UNIT"; then
    note "unit $UNIT: up to date"
    unit_changed=0
else
    # The unit is ours: replaced on every upgrade. Local changes go into `systemctl edit edge`.
    run install -m 0644 "$SRC/deploy/edge.service" "$UNIT"
    unit_changed=1
fi
if [[ -n "$ROOT" ]]; then
    run systemctl --root="$ROOT" enable edge.service
else
    if ((unit_changed)); then
        run systemctl daemon-reload
    fi
    run systemctl enable edge.service
fi

# ---------------------------------------------------------------- 7. udev rule

if ((WITH_UDEV)); then
    if [[ -e "$UDEV_RULE" ]]; then
        note "udev rule $UDEV_RULE: exists, kept as it is"
    else
        run mkdir -p "$(dirname "$UDEV_RULE")"
        run install -m 0644 "$SRC/deploy/99-edge-rfid.rules" "$UDEV_RULE"
        if [[ -z "$ROOT" ]]; then
            run udevadm control --reload
            run udevadm trigger --subsystem-match=tty
        fi
    fi
fi

if ((START_NOW)) && [[ -z "$ROOT" ]]; then
    run systemctl restart edge.service
fi

# ---------------------------------------------------------------- next steps

cat <<EOF

Installed${ROOT:+ into $ROOT}$( ((DRY_RUN)) && echo " (dry run: nothing was changed)").
Next:
  1. edit $ETC/cell.yaml for this cell (camera address, reader port, PLC map, calibration)
  2. check it:   sudo -u edge $VENV/bin/edge config check /etc/edge/cell.yaml
  3. start it:   systemctl start edge    (logs: journalctl -u edge -f)
  4. watch it:   $VENV/bin/edge health   (page: http://127.0.0.1:8081/cycles/last)
EOF
