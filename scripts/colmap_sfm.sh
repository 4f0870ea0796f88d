#!/usr/bin/env bash
# Structure from motion with Debian's COLMAP (3.8, CPU only) on a folder of images:
# feature extraction, matching, incremental mapping and text export.
#
#   scripts/colmap_sfm.sh [--pairs PAIRS.txt] IMAGES OUT
#
# --pairs PAIRS.txt: match only the listed image pairs (hloc's format: `name0 name1` per line,
# names relative to IMAGES, `#` comments and blank lines ignored), through COLMAP's
# `matches_importer --match_type pairs`, instead of the exhaustive/sequential matcher; e.g. the
# output of `reloc-pdr pairs --top 50`.
#
# When the mapper splits the images into models that share images, they are merged
# (model_merger + bundle_adjuster) into OUT/sparse/merged/.
# Writes OUT/database.db, OUT/sparse/<k>/ (COLMAP's binary models) and OUT/model/
# {cameras,images,points3D}.txt: the text export of the largest model (most registered
# images). Environment (optional):
#   MATCHER=exhaustive|sequential  default: exhaustive up to 150 images, else sequential
#   CAMERA_MODEL=SIMPLE_RADIAL     COLMAP camera model; one camera is shared by all images
#   THREADS=N                      default: all cores
#   INIT_MIN_TRI_ANGLE=4, INIT_MIN_NUM_INLIERS=50   mapper initialisation (see below)
#   MAPPER_TRIES=3                 matching + mapping attempts while the largest model misses images
#   MAPPING_ONLY=1                 reuse OUT/database.db (features and matches) and map again
# Headless: runs with QT_QPA_PLATFORM=offscreen.
set -euo pipefail

PAIRS=""
ARGS=()
while [ $# -gt 0 ]; do
  case "$1" in
    --pairs)
      if [ $# -lt 2 ]; then
        echo "error: --pairs needs a file" >&2
        exit 2
      fi
      PAIRS=$2
      shift 2 ;;
    --pairs=*)
      PAIRS=${1#--pairs=}
      shift ;;
    -*)
      echo "error: unknown option $1" >&2
      echo "usage: $0 [--pairs PAIRS.txt] IMAGES OUT" >&2
      exit 2 ;;
    *)
      ARGS+=("$1")
      shift ;;
  esac
done
if [ ${#ARGS[@]} -ne 2 ]; then
  echo "usage: $0 [--pairs PAIRS.txt] IMAGES OUT" >&2
  exit 2
fi
IMAGES=${ARGS[0]}
OUT=${ARGS[1]}
if [ -n "$PAIRS" ]; then
  if [ ! -f "$PAIRS" ]; then
    echo "error: pairs file $PAIRS does not exist" >&2
    exit 1
  fi
  # Absolute, so COLMAP finds it whatever its working directory.
  PAIRS=$(cd "$(dirname "$PAIRS")" && pwd)/$(basename "$PAIRS")
  # Every named image must exist: COLMAP would otherwise skip the pair silently.
  lineno=0
  while IFS= read -r line || [ -n "$line" ]; do
    lineno=$((lineno + 1))
    line=${line%%#*}
    [ -z "${line// /}" ] && continue
    read -r a b rest <<<"$line"
    if [ -z "$b" ] || [ -n "$rest" ]; then
      echo "error: $PAIRS:$lineno: expected two image names, got: $line" >&2
      exit 1
    fi
    for n in "$a" "$b"; do
      if [ ! -f "$IMAGES/$n" ]; then
        echo "error: $PAIRS:$lineno: image $n is not in $IMAGES" >&2
        exit 1
      fi
    done
  done <"$PAIRS"
  MATCHER=pairs
fi
if [ ! -d "$IMAGES" ]; then
  echo "error: image folder $IMAGES does not exist" >&2
  exit 1
fi
if ! command -v colmap >/dev/null 2>&1; then
  echo "error: colmap is not installed (scripts/setup.sh installs Debian's colmap)" >&2
  exit 1
fi
export QT_QPA_PLATFORM=offscreen
N_IMAGES=$(find "$IMAGES" -maxdepth 1 -type f \( -iname '*.png' -o -iname '*.jpg' -o -iname '*.jpeg' \) | wc -l)
if [ "$N_IMAGES" -lt 2 ]; then
  echo "error: $IMAGES holds $N_IMAGES images; SfM needs at least 2" >&2
  exit 1
fi
THREADS=${THREADS:-$(nproc)}
TRIES=${MAPPER_TRIES:-3}
if ! [ "$TRIES" -ge 1 ] 2>/dev/null; then
  echo "error: MAPPER_TRIES must be a positive integer, got $TRIES" >&2
  exit 1
fi
CAMERA_MODEL=${CAMERA_MODEL:-SIMPLE_RADIAL}
if [ -z "${MATCHER:-}" ]; then
  if [ "$N_IMAGES" -le 150 ]; then MATCHER=exhaustive; else MATCHER=sequential; fi
fi

DB="$OUT/database.db"
if [ "${MAPPING_ONLY:-0}" = 1 ] && [ ! -f "$DB" ]; then
  echo "error: MAPPING_ONLY=1 needs the database of an earlier run, $DB" >&2
  exit 1
fi
mkdir -p "$OUT"
[ "${MAPPING_ONLY:-0}" = 1 ] || rm -f "$DB"
log() { echo "[colmap_sfm] $*" >&2; }
# Runs a COLMAP step with its output in OUT/<name>.log; on failure shows the log's tail.
run() {
  local name=$1
  shift
  if ! colmap "$@" >"$OUT/$name.log" 2>&1; then
    echo "error: colmap $1 failed (last lines of $OUT/$name.log):" >&2
    tail -n 5 "$OUT/$name.log" >&2
    exit 1
  fi
}

# Matches the images (the chosen matcher) into the database.
match_images() {
  log "$MATCHER matching"
  case "$MATCHER" in
    exhaustive)
      run matcher exhaustive_matcher --database_path "$DB" \
        --SiftMatching.use_gpu 0 --SiftMatching.num_threads "$THREADS" ;;
    pairs)
      N_PAIRS=$(grep -cv '^[[:space:]]*\(#\|$\)' "$PAIRS" || true)
      log "$N_PAIRS pairs from $PAIRS"
      run matcher matches_importer --database_path "$DB" \
        --match_list_path "$PAIRS" --match_type pairs \
        --SiftMatching.use_gpu 0 --SiftMatching.num_threads "$THREADS" ;;
    sequential)
      run matcher sequential_matcher --database_path "$DB" --SequentialMatching.overlap 15 \
        --SiftMatching.use_gpu 0 --SiftMatching.num_threads "$THREADS" ;;
    *)
      echo "error: MATCHER must be exhaustive or sequential (or use --pairs), got $MATCHER" >&2
      exit 1 ;;
  esac
}

if [ "${MAPPING_ONLY:-0}" = 1 ]; then
  log "mapping only: reusing $DB"
else
  log "feature extraction ($N_IMAGES images, $CAMERA_MODEL)"
  run feature_extractor feature_extractor \
    --database_path "$DB" --image_path "$IMAGES" \
    --ImageReader.single_camera 1 --ImageReader.camera_model "$CAMERA_MODEL" \
    --SiftExtraction.use_gpu 0 --SiftExtraction.num_threads "$THREADS"

  match_images
fi

# Initialisation relaxed for walking captures (forward motion, small baselines between
# neighbouring frames, weak texture): COLMAP's defaults are 16 degrees and 100 inliers.
# Bundle adjustment capped at 20 global / 10 local iterations and run less often (every 40 %
# growth instead of 10 %): on 66 images this takes the mapper from 5 min to 40 s on 2 cores
# with the same registration.
map_once() {
  run mapper mapper --database_path "$DB" --image_path "$IMAGES" --output_path "$1" \
    --Mapper.num_threads "$THREADS" \
    --Mapper.init_min_tri_angle "${INIT_MIN_TRI_ANGLE:-4}" \
    --Mapper.init_min_num_inliers "${INIT_MIN_NUM_INLIERS:-50}" \
    --Mapper.abs_pose_min_num_inliers 15 \
    --Mapper.ba_global_max_num_iterations 20 --Mapper.ba_local_max_num_iterations 10 \
    --Mapper.ba_global_images_ratio 1.4 --Mapper.ba_global_points_ratio 1.4
}
# The largest model of a mapper output folder: exports it as text to $2 and prints
# "<registered images> <model folder>" (0 and nothing when the folder holds no model).
largest_model() {
  local dir=$1 export_to=$2 model tmp n best="" best_n=0
  for model in "$dir"/*/; do
    [ -d "$model" ] || continue
    tmp=$(mktemp -d)
    colmap model_converter --input_path "$model" --output_path "$tmp" --output_type TXT >/dev/null 2>&1
    n=$(sed -n 's/^# Number of images: \([0-9]*\).*/\1/p' "$tmp/images.txt")
    if [ "${n:-0}" -gt "$best_n" ]; then
      best_n=$n
      best=$model
      rm -rf "$export_to"
      mv "$tmp" "$export_to"
    else
      rm -rf "$tmp"
    fi
  done
  echo "$best_n $best"
}

# Images registered in one model only, counted (model folder in $1).
model_images() {
  local tmp n
  tmp=$(mktemp -d)
  colmap model_converter --input_path "$1" --output_path "$tmp" --output_type TXT >/dev/null 2>&1
  n=$(sed -n 's/^# Number of images: \([0-9]*\).*/\1/p' "$tmp/images.txt" 2>/dev/null)
  rm -rf "$tmp"
  echo "${n:-0}"
}
# When the mapper split the images into several models that share images (a new model may
# re-register images of an earlier one), merges them into the largest with COLMAP's
# model_merger (a similarity from the shared images), then bundle-adjusts the result, written
# as the model folder $1/merged.
merge_models() {
  local dir=$1 m n cur="" tmp merged=0 order=()
  for m in "$dir"/*/; do
    [ -d "$m" ] || continue
    order+=("$(model_images "$m") $m")
  done
  [ ${#order[@]} -ge 2 ] || return 0
  mapfile -t order < <(printf '%s\n' "${order[@]}" | sort -rn)
  cur=${order[0]#* }
  for entry in "${order[@]:1}"; do
    m=${entry#* }
    tmp=$(mktemp -d)
    if colmap model_merger --input_path1 "$cur" --input_path2 "$m" --output_path "$tmp" \
      >>"$OUT/model_merger.log" 2>&1; then
      [ "$merged" = 1 ] && rm -rf "$cur"
      cur=$tmp
      merged=1
    else
      rm -rf "$tmp"
    fi
  done
  [ "$merged" = 1 ] || return 0
  run bundle_adjuster bundle_adjuster --input_path "$cur" --output_path "$cur" \
    --BundleAdjustment.max_num_iterations 50
  mkdir -p "$dir/merged"
  mv "$cur"/* "$dir/merged/"
  rm -rf "$cur"
  log "merged the split models into one of $(model_images "$dir/merged") images"
}

# COLMAP is not deterministic (the matcher's two-view RANSAC on several threads): on a walk
# the mapper now and then loses the thread and splits the images into several models, and a
# split database splits the same way on every mapper run. Models that share images are merged;
# when the largest model still misses images, the matches are made again and mapped again, up
# to MAPPER_TRIES attempts in all, and the attempt with the largest model is kept.
rm -rf "$OUT/sparse" "$OUT/model" "$OUT"/sparse.try "$OUT"/model.try
mkdir -p "$OUT/sparse"
best_n=0
best=""
for try in $(seq 1 "$TRIES"); do
  if [ "$try" -gt 1 ]; then
    # The same matches split the same way again: match anew (two-view RANSAC draws differ).
    log "matching again (attempt $try of at most $TRIES)"
    run database_cleaner database_cleaner --type matches --database_path "$DB"
    match_images
  fi
  log "mapping (attempt $try of at most $TRIES)"
  mkdir -p "$OUT/sparse.try"
  map_once "$OUT/sparse.try"
  merge_models "$OUT/sparse.try"
  read -r n model < <(largest_model "$OUT/sparse.try" "$OUT/model.try")
  log "attempt $try: largest model has $n of $N_IMAGES images"
  if [ "$n" -gt "$best_n" ]; then
    best_n=$n
    rm -rf "$OUT/sparse" "$OUT/model"
    mv "$OUT/sparse.try" "$OUT/sparse"
    mv "$OUT/model.try" "$OUT/model"
    best=$OUT/sparse/$(basename "$model")/
  fi
  rm -rf "$OUT/sparse.try" "$OUT/model.try"
  [ "$best_n" -ge "$N_IMAGES" ] && break
done
if [ -z "$best" ]; then
  echo "error: COLMAP reconstructed no model (see $OUT/mapper.log)" >&2
  exit 1
fi
log "registered $best_n of $N_IMAGES images (model $best); text export in $OUT/model"
