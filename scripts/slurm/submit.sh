#!/usr/bin/env bash
# Submits the COLMAP + featurebooster chain to Slurm (docs/slurm.md), each step waiting for the
# one before (afterok; a failed step cancels those after it):
#   extract (array) -> merge -> boost -> match (array) -> import + verify -> mapper
# Prints one line per job: STEP JOB_ID. The workspace must be on a file system every node sees.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
# shellcheck source=lib.sh
source "$here/lib.sh"

usage() {
  cat <<'TEXT'
Usage: submit.sh --image_path DIR --workspace DIR --num_shards N --model MODEL [options]
  --image_path DIR              images (every file below it, as COLMAP reads a folder)
  --workspace DIR               shared folder for lists/, extract/, merged.db, database.db,
                                matches/, sparse/ and logs/
  --num_shards N                extraction and matching shards (array tasks)
  --model MODEL                 colmap_boost boost --model (sift or rootsift: no boosting)
  --partition NAME              Slurm partition (default: the cluster's)
  --colmap_path PATH            COLMAP binary on the nodes (default: $COLMAP_EXE, else colmap)
  --colmap_boost_path PATH      colmap_boost binary on the nodes (default: colmap_boost)
  --cpus_per_task N             CPUs of every job (default 4)
  --verify_threads N            threads of COLMAP's verification (default: the job's CPUs;
                                1 gives the two-view geometries of an unsharded run)
  --match_type TYPE             exhaustive (default) or pairs
  --match_list_path FILE        for pairs: lines of 'NAME1 NAME2'
  --match_args "ARGS"           further colmap_boost match options, e.g. "--max_ratio 0.9"
  --feature_extractor_args "ARGS"  further colmap feature_extractor options
  --mapper_args "ARGS"          further colmap mapper options
  --sbatch_args "ARGS"          further sbatch options for every job, e.g. "--time=2:00:00"
  --overwrite 0|1               replace an earlier run in the workspace (default 0)
TEXT
}
if [ $# -eq 0 ] || [ "$1" = -h ] || [ "$1" = --help ]; then
  usage
  exit 0
fi

opt_image_path='' opt_workspace='' opt_num_shards='' opt_model='' opt_partition=''
opt_colmap_path=${COLMAP_EXE:-colmap}
opt_colmap_boost_path=colmap_boost
opt_cpus_per_task=4
opt_verify_threads=''
opt_match_type=exhaustive
opt_match_list_path=''
opt_match_args='' opt_feature_extractor_args='' opt_mapper_args='' opt_sbatch_args=''
opt_overwrite=0
parse_options image_path workspace num_shards model partition colmap_path colmap_boost_path \
  cpus_per_task verify_threads match_type match_list_path match_args feature_extractor_args \
  mapper_args sbatch_args overwrite -- "$@"
require image_path workspace num_shards model
[[ $opt_num_shards =~ ^[1-9][0-9]*$ ]] || die "--num_shards must be a positive integer"
[[ $opt_cpus_per_task =~ ^[1-9][0-9]*$ ]] || die "--cpus_per_task must be a positive integer"
[ -d "$opt_image_path" ] || die "--image_path '$opt_image_path' is not a folder"
need_tool sbatch sbatch > /dev/null
colmap=$(need_tool COLMAP "$opt_colmap_path")
boost=$(need_tool colmap_boost "$opt_colmap_boost_path")
raw_feature=sift
if [ "$opt_model" = sift ] || [ "$opt_model" = rootsift ]; then
  raw_feature=$opt_model
elif [ ! -f "$opt_model" ]; then
  "$boost" models --model "$opt_model" > /dev/null || die "--model '$opt_model' is not usable"
fi
if [ "$opt_match_type" = pairs ]; then
  [ -f "$opt_match_list_path" ] || die "--match_type pairs needs --match_list_path (a file)"
  opt_match_list_path=$(realpath "$opt_match_list_path")
fi
# One camera for all images would become one camera per shard: refused rather than different.
one_camera='--ImageReader\.single_camera(_per_folder)?[= ]+(1|true)( |$)'
if [ "$opt_num_shards" -gt 1 ] && [[ $opt_feature_extractor_args =~ $one_camera ]]; then
  die "'${BASH_REMATCH[0]}' would give each extraction shard its own camera; use --num_shards 1"
fi
for a in database_path image_path image_list_path; do
  if [[ " $opt_feature_extractor_args " == *" --$a "* ]]; then
    die "--feature_extractor_args must not set --$a: the extract step sets it"
  fi
done

ws=$(realpath -m "$opt_workspace")
images=$(realpath "$opt_image_path")
[[ $ws/ != "$images"/* ]] || die "--workspace '$ws' is inside --image_path: COLMAP would read it"
mkdir -p "$ws"
if [ -e "$ws/database.db" ] || [ -e "$ws/merged.db" ] || [ -e "$ws/sparse" ]; then
  [ "$opt_overwrite" = 1 ] || die "workspace '$ws' holds an earlier run; pass --overwrite 1"
fi
rm -rf "$ws/lists" "$ws/extract" "$ws/matches" "$ws/sparse" "$ws/merged.db" "$ws/database.db"
mkdir -p "$ws/lists" "$ws/logs"

# The images in name order (as COLMAP sorts a folder), dealt in runs: shard k gets the k-th run,
# so the merged database numbers them as one extraction in name order does.
all="$ws/lists/all.txt"
(cd "$images" && find . -type f ! -name '.*' | sed 's|^\./||' | LC_ALL=C sort) > "$all"
num_images=$(wc -l < "$all")
[ "$num_images" -gt 0 ] || die "no files in --image_path '$images'"
extract_shards=$((opt_num_shards < num_images ? opt_num_shards : num_images))
awk -v n="$num_images" -v k="$extract_shards" -v dir="$ws/lists" \
  '{ s = int((NR - 1) * k / n); print > (dir "/images-" s ".txt") }' "$all"

common=(--parsable --kill-on-invalid-dep=yes --cpus-per-task "$opt_cpus_per_task"
  --export "ALL,FB_SLURM_DIR=$here")
[ -z "$opt_partition" ] || common+=(--partition "$opt_partition")
read -r -a extra <<< "$opt_sbatch_args"
common+=("${extra[@]}")
# If a submission fails, the jobs submitted before it are cancelled.
submitted=()
cancel_on_failure() {
  local status=$?
  [ "$status" -eq 0 ] || [ ${#submitted[@]} -eq 0 ] || scancel "${submitted[@]}"
  remove_temps
}
trap cancel_on_failure EXIT
# submit NAME DEPENDENCY SBATCH_OPTION... -- SCRIPT ARG...: prints the job id.
submit() {
  local name=$1 after=$2 opts=()
  shift 2
  while [ "$1" != -- ]; do opts+=("$1"); shift; done
  shift
  [ -z "$after" ] || opts+=(--dependency "afterok:$after")
  sbatch "${common[@]}" --job-name "fb-$name" "${opts[@]}" "$@" | cut -d ';' -f 1
}
log="$ws/logs/%x-%j.out"
array_log="$ws/logs/%x-%A_%a.out"
last=$((extract_shards - 1))
extract=$(submit extract "" --array "0-$last" --output "$array_log" -- "$here/extract.sh" \
  --workspace "$ws" --image_path "$images" --colmap_path "$colmap" \
  --feature_extractor_args "$opt_feature_extractor_args")
submitted+=("$extract")
merge=$(submit merge "$extract" --output "$log" -- "$here/merge.sh" \
  --workspace "$ws" --num_shards "$extract_shards" --colmap_path "$colmap")
submitted+=("$merge")
boosted=$(submit boost "$merge" --output "$log" -- "$here/boost.sh" \
  --workspace "$ws" --model "$opt_model" --colmap_boost_path "$boost")
submitted+=("$boosted")
match=$(submit match "$boosted" --array "0-$((opt_num_shards - 1))" --output "$array_log" -- \
  "$here/match.sh" --workspace "$ws" --num_shards "$opt_num_shards" --colmap_boost_path "$boost" \
  --match_type "$opt_match_type" --match_list_path "$opt_match_list_path" \
  --raw_feature "$raw_feature" --match_args "$opt_match_args")
submitted+=("$match")
import=$(submit import "$match" --output "$log" -- "$here/import_verify.sh" \
  --workspace "$ws" --colmap_path "$colmap" --colmap_boost_path "$boost" \
  --num_threads "${opt_verify_threads:-$opt_cpus_per_task}")
submitted+=("$import")
mapper=$(submit mapper "$import" --output "$log" -- "$here/mapper.sh" \
  --workspace "$ws" --image_path "$images" --colmap_path "$colmap" --mapper_args "$opt_mapper_args")
printf '%s %s\n' extract "$extract" merge "$merge" boost "$boosted" match "$match" \
  import "$import" mapper "$mapper"
