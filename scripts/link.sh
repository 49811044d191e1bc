#!/usr/bin/env bash
# Puts `chaincal` on PATH (install.sh calls it): a symbolic link to this checkout's
# .venv/bin/chaincal in CHAINCAL_BIN_DIR, by default /usr/local/bin as root and ~/.local/bin
# otherwise (on PATH in Debian's default profile once the folder exists; a new login shell
# picks it up). The link points at the checkout that ran it last.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -n "${CHAINCAL_BIN_DIR:-}" ]; then
  bin_dir=$CHAINCAL_BIN_DIR
elif [ "$(id -u)" = 0 ]; then
  bin_dir=/usr/local/bin
else
  bin_dir="$HOME/.local/bin"
fi
[ -x .venv/bin/chaincal ] || { echo "link: .venv/bin/chaincal is missing; run bash scripts/install.sh" >&2; exit 1; }
mkdir -p "$bin_dir"
ln -sfn "$PWD/.venv/bin/chaincal" "$bin_dir/chaincal"
case ":$PATH:" in
  *":$bin_dir:"*) echo "install: chaincal is on PATH ($bin_dir/chaincal -> $PWD/.venv/bin/chaincal)" ;;
  *) echo "install: linked $bin_dir/chaincal; $bin_dir is not on PATH: add it (export PATH=\"$bin_dir:\$PATH\") or run $PWD/.venv/bin/chaincal" ;;
esac
