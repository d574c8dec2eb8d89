# Split the warp-lang wheel (149 MB, more than one device call's 64 MiB) into pieces that each travel
# in one call beside the checkout: .whl_warp/partN/ (git-ignored) holds piece N and manifest.txt (the
# wheel's name, piece count, the whole wheel's sha256 and each piece's). On the GPU machine
# `bash bench/gpu/step.sh warp_piece N` (carry .whl_warp/partN) keeps piece N in /tmp/warp_parts/, and
# the last piece joins them, checks the sha256 and installs warp-lang into /tmp/site_warp.
#   bash bench/gpu/warp_wheels.sh [WHEEL]      (PIECE_MIB=48 by default: the checkout's tracked files
#                                               are ~10 MiB, so a call carries one piece with room left)
# The wheel, if missing (on a machine with PyPI):
#   python3 -m pip download --no-deps --only-binary=:all: --python-version 3.12 \
#     --platform manylinux_2_28_x86_64 warp-lang==1.19.0 -d /tmp/whl_warp
set -euo pipefail
cd "$(dirname "$0")/../.."
whl=${1:-/tmp/whl_warp/warp_lang-1.19.0-py3-none-manylinux_2_28_x86_64.whl}
mib=${PIECE_MIB:-48}
if [ ! -f "$whl" ]; then
  echo "no wheel at $whl; get it with: python3 -m pip download --no-deps --only-binary=:all:" \
       "--python-version 3.12 --platform manylinux_2_28_x86_64 warp-lang==1.19.0 -d /tmp/whl_warp" >&2
  exit 2
fi
if ! [ "$mib" -ge 1 ] 2>/dev/null || [ "$mib" -ge 60 ]; then
  echo "PIECE_MIB=$mib is out of range; allowed: 1 to 59" >&2
  exit 2
fi
rm -rf .whl_warp
mkdir -p .whl_warp/tmp
split -b "${mib}M" -d -a 2 "$whl" .whl_warp/tmp/piece.
pieces=(.whl_warp/tmp/piece.*)
n=${#pieces[@]}
{
  echo "wheel $(basename "$whl")"
  echo "pieces $n"
  echo "sha256 $(sha256sum "$whl" | cut -d' ' -f1)"
  i=1
  for p in "${pieces[@]}"; do
    echo "piece $i $(stat -c %s "$p") $(sha256sum "$p" | cut -d' ' -f1)"
    i=$((i + 1))
  done
} > .whl_warp/tmp/manifest.txt
i=1
for p in "${pieces[@]}"; do
  mkdir -p ".whl_warp/part$i"
  mv "$p" ".whl_warp/part$i/piece"
  cp .whl_warp/tmp/manifest.txt ".whl_warp/part$i/manifest.txt"
  i=$((i + 1))
done
rm -rf .whl_warp/tmp
cat .whl_warp/part1/manifest.txt
du -sh .whl_warp/part*
