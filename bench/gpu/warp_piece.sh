# `bash bench/gpu/step.sh warp_piece N`: keep piece N of the warp-lang wheel (carried in
# .whl_warp/partN/, see bench/gpu/warp_wheels.sh) in /tmp/warp_parts/, which outlives the call on a
# warm machine; the last piece joins the pieces, checks the wheel's sha256 against the manifest
# carried with every piece and installs warp-lang into /tmp/site_warp. A missing or damaged piece is
# named, with the call that brings it, and the exit status is non-zero (4).
set -u
n=${1:-}
if ! [ "$n" -ge 1 ] 2>/dev/null; then
  echo "usage: bash bench/gpu/step.sh warp_piece N (N >= 1, the piece carried in .whl_warp/partN)"; exit 2
fi
src=.whl_warp/part$n
if [ ! -f "$src/piece" ] || [ ! -f "$src/manifest.txt" ]; then
  echo "piece $n is not in this call: carry $src (made by bench/gpu/warp_wheels.sh)"; exit 4
fi
total=$(awk '$1 == "pieces" {print $2}' "$src/manifest.txt")
wheel=$(awk '$1 == "wheel" {print $2}' "$src/manifest.txt")
whole=$(awk '$1 == "sha256" {print $2}' "$src/manifest.txt")
want() { awk -v i="$1" '$1 == "piece" && $2 == i {print $4}' "$src/manifest.txt"; }
dst=/tmp/warp_parts
mkdir -p "$dst"
[ -f "$dst/manifest.txt" ] && ! cmp -s "$dst/manifest.txt" "$src/manifest.txt" && {
  echo "/tmp/warp_parts holds pieces of another wheel split; starting over with this one"; rm -f "$dst"/*; }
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
cat $(for i in $(seq 1 "$total"); do echo "$dst/piece$i"; done) > "/tmp/$wheel"
if [ "$(sha256sum "/tmp/$wheel" | cut -d' ' -f1)" != "$whole" ]; then
  echo "the joined wheel's sha256 differs from the manifest's; split again"; rm -f "/tmp/$wheel"; exit 4
fi
echo "joined $wheel, sha256 ok"
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site_warp \
  "/tmp/$wheel" || { echo "pip could not install /tmp/$wheel"; exit 4; }
rm -f "/tmp/$wheel"
PYTHONPATH=/tmp/site_warp python3 -c "
import warp as wp
wp.config.log_level = wp.LOG_WARNING
wp.init()
print('warp-lang', wp.__version__, 'installed in /tmp/site_warp; CUDA devices:', wp.get_cuda_device_count())
" || { echo "warp-lang does not import from /tmp/site_warp"; exit 4; }
