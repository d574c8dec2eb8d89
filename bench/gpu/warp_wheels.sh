# Pack warp-lang for the GPU machine in as few device calls as it takes: one call carries at most
# 64 MiB with the checkout's tracked files (~19 MiB now, docs/paper_study mostly), and the wheel is
# 149 MB. The wheel is unpacked and re-packed as a tar.xz of what runs on CUDA: warp-clang.so (66 MB,
# the LLVM that compiles CPU kernels; Warp runs without it and has no CPU device then), the examples
# and the tests are left out, so 101 MB of xz becomes ~80 MB, which is two pieces instead of four.
# .whl_warp/partN/ (git-ignored) holds piece N and manifest.txt (the file's name, piece count, the
# whole file's sha256 and each piece's). On the GPU machine `bash bench/gpu/step.sh warp_piece N`
# (carry .whl_warp/partN) keeps piece N in /tmp/warp_parts/, and the last piece joins them, checks
# the sha256 and unpacks warp-lang into /tmp/site_warp.
#   bash bench/gpu/warp_wheels.sh [WHEEL]     (PIECE_MIB: the largest piece, by default what the
#                                              checkout leaves of 64 MiB less 1 MiB; xz -9e: ~6 min)
# The wheel, if missing (on a machine with PyPI):
#   python3 -m pip download --no-deps --only-binary=:all: --python-version 3.12 \
#     --platform manylinux_2_28_x86_64 warp-lang==1.19.0 -d /tmp/whl_warp
set -euo pipefail
cd "$(dirname "$0")/../.."
whl=${1:-/tmp/whl_warp/warp_lang-1.19.0-py3-none-manylinux_2_28_x86_64.whl}
if [ ! -f "$whl" ]; then
  echo "no wheel at $whl; get it with: python3 -m pip download --no-deps --only-binary=:all:" \
       "--python-version 3.12 --platform manylinux_2_28_x86_64 warp-lang==1.19.0 -d /tmp/whl_warp" >&2
  exit 2
fi
tracked=$(git ls-files -z | xargs -0 stat -c %s 2>/dev/null | awk '{s += $1} END {print s}')
room_mib=$(( (64 * 1048576 - tracked) / 1048576 - 1 ))
mib=${PIECE_MIB:-$room_mib}
if ! [ "$mib" -ge 1 ] 2>/dev/null || [ "$mib" -gt "$room_mib" ]; then
  echo "PIECE_MIB=$mib is out of range; allowed: 1 to $room_mib (64 MiB less the checkout's" \
       "$((tracked / 1048576)) MiB of tracked files, less 1)" >&2
  exit 2
fi
pieces_dir=${WARP_PIECES:-.whl_warp}   # a test points it elsewhere
name=$(basename "$whl" .whl).cuda.tar.xz
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
python3 -m zipfile -e "$whl" "$work/tree" || { echo "$whl is not a wheel (zip) file" >&2; exit 2; }
rm -rf "$work/tree/warp/bin/warp-clang.so" "$work/tree/warp/examples" "$work/tree/warp/tests"
echo "packing $name (xz -9e, a few minutes)"
tar cf - -C "$work/tree" --sort=name --owner=0 --group=0 --mtime=@0 . | xz -9e -T2 > "$work/$name"
rm -rf "$pieces_dir"
mkdir -p "$pieces_dir/tmp"
split -b "${mib}M" -d -a 2 "$work/$name" "$pieces_dir/tmp/piece."
pieces=("$pieces_dir"/tmp/piece.*)
n=${#pieces[@]}
{
  echo "wheel $name"
  echo "pieces $n"
  echo "sha256 $(sha256sum "$work/$name" | cut -d' ' -f1)"
  i=1
  for p in "${pieces[@]}"; do
    echo "piece $i $(stat -c %s "$p") $(sha256sum "$p" | cut -d' ' -f1)"
    i=$((i + 1))
  done
} > "$pieces_dir/tmp/manifest.txt"
i=1
for p in "${pieces[@]}"; do
  mkdir -p "$pieces_dir/part$i"
  mv "$p" "$pieces_dir/part$i/piece"
  cp "$pieces_dir/tmp/manifest.txt" "$pieces_dir/part$i/manifest.txt"
  i=$((i + 1))
done
rm -rf "$pieces_dir/tmp"
cat "$pieces_dir/part1/manifest.txt"
du -sh "$pieces_dir"/part*
echo "each call carries one piece with the checkout's $((tracked / 1048576)) MiB: run, one after another" \
     "on one warm machine, bash bench/gpu/step.sh warp_piece N for N = 1..$n"
