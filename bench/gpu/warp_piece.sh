# `bash bench/gpu/step.sh warp_piece N`: keep piece N of the warp-lang wheel (carried in
# .whl_warp/partN/, see bench/gpu/warp_wheels.sh) in /tmp/warp_parts/, which outlives the call on a
# warm machine; the last piece joins the pieces, checks the sha256 against the manifest carried
# with every piece and unpacks warp-lang (its CUDA tree) into /tmp/site_warp. A missing or damaged piece is
# named, with the call that brings it, and the exit status is non-zero (4).
set -u
n=${1:-}
if ! [ "$n" -ge 1 ] 2>/dev/null; then
  echo "usage: bash bench/gpu/step.sh warp_piece N (N >= 1, the piece carried in .whl_warp/partN)"; exit 2
fi
src=${WARP_PIECES:-.whl_warp}/part$n
if [ ! -f "$src/piece" ] || [ ! -f "$src/manifest.txt" ]; then
  echo "piece $n is not in this call: carry $src (made by bench/gpu/warp_wheels.sh)"; exit 4
fi
total=$(awk '$1 == "pieces" {print $2}' "$src/manifest.txt")
wheel=$(awk '$1 == "wheel" {print $2}' "$src/manifest.txt")
whole=$(awk '$1 == "sha256" {print $2}' "$src/manifest.txt")
want() { awk -v i="$1" '$1 == "piece" && $2 == i {print $4}' "$src/manifest.txt"; }
dst=${WARP_PARTS:-/tmp/warp_parts}   # where the pieces wait (a test points it elsewhere)
site=${WARP_SITE:-/tmp/site_warp}
mkdir -p "$dst"
[ -f "$dst/manifest.txt" ] && ! cmp -s "$dst/manifest.txt" "$src/manifest.txt" && {
  echo "$dst holds pieces of another split; starting over with this one"; rm -f "$dst"/*; }
cp "$src/manifest.txt" "$dst/manifest.txt"
if [ "$(sha256sum "$src/piece" | cut -d' ' -f1)" != "$(want "$n")" ]; then
  echo "piece $n is damaged (sha256 differs from the manifest); split the wheel again"; exit 4
fi
cp "$src/piece" "$dst/piece$n"
echo "piece $n of $total of $wheel kept in $dst ($(stat -c %s "$dst/piece$n") bytes)"
missing=()
for i in $(seq 1 "$total"); do
  if [ ! -f "$dst/piece$i" ] || [ "$(sha256sum "$dst/piece$i" | cut -d' ' -f1)" != "$(want "$i")" ]; then
    missing+=("$i")
  fi
done
if [ "$n" -lt "$total" ]; then
  [ ${#missing[@]} -gt 0 ] && echo "still to come: piece(s) ${missing[*]} (one call each: bash bench/gpu/step.sh warp_piece N)"
  # earlier pieces must be here already: a machine that went back lost them
  for i in "${missing[@]}"; do
    if [ "$i" -lt "$n" ]; then
      echo "piece $i is missing from $dst (a fresh machine?): run warp_piece $i again first"; exit 4
    fi
  done
  exit 0
fi
if [ ${#missing[@]} -gt 0 ]; then
  echo "cannot join: piece(s) ${missing[*]} missing from $dst (a fresh machine loses them): run" \
       "bash bench/gpu/step.sh warp_piece N for each, carrying .whl_warp/partN"; exit 4
fi
cat $(for i in $(seq 1 "$total"); do echo "$dst/piece$i"; done) > "$dst/$wheel"
if [ "$(sha256sum "$dst/$wheel" | cut -d' ' -f1)" != "$whole" ]; then
  echo "the joined file's sha256 differs from the manifest's; split again"; rm -f "$dst/$wheel"; exit 4
fi
echo "joined $wheel, sha256 ok"
rm -rf "$site" && mkdir -p "$site"
tar xJf "$dst/$wheel" -C "$site" || { echo "could not unpack $dst/$wheel"; exit 4; }
rm -f "$dst/$wheel" "$dst"/piece*
PYTHONPATH=$site python3 -c "
import warp as wp
wp.config.log_level = wp.LOG_WARNING
wp.init()
n = wp.get_cuda_device_count()
print('warp-lang', wp.__version__, 'unpacked in $site; CUDA devices:', n)
raise SystemExit(0 if n > 0 else 1)
" || { echo "warp-lang does not import from $site, or sees no CUDA device"; exit 4; }
