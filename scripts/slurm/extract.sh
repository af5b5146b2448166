#!/usr/bin/env bash
#SBATCH --job-name=fb-extract
#SBATCH --cpus-per-task=4
# Step 1 (docs/slurm.md), one job array task per shard: COLMAP's SIFT for the images listed in
# WORKSPACE/lists/images-I.txt (submit.sh writes the lists) into WORKSPACE/extract/shard-I.db.
# Options as one unsharded extraction: CPU SIFT, the job's CPUs, then --feature_extractor_args.
set -euo pipefail
lib="${FB_SLURM_DIR:-$(dirname "$0")}/lib.sh"
[ -f "$lib" ] || { echo "$0: cannot find $lib; set FB_SLURM_DIR to scripts/slurm" >&2; exit 2; }
# shellcheck source=lib.sh
source "$lib"

opt_workspace='' opt_image_path='' opt_shard_index=''
opt_colmap_path=${COLMAP_EXE:-colmap}
opt_feature_extractor_args=''
parse_options workspace image_path colmap_path feature_extractor_args shard_index -- "$@"
require workspace image_path
i=$(shard_index)
colmap=$(need_tool COLMAP "$opt_colmap_path")
[ -d "$opt_image_path" ] || die "--image_path '$opt_image_path' is not a folder"
list="$opt_workspace/lists/images-$i.txt"
[ -s "$list" ] || die "no image list '$list' for shard $i (submit.sh writes the lists)"
read -r -a extra <<< "$opt_feature_extractor_args"
prefix=$(extraction_prefix "$colmap")

out="$opt_workspace/extract/shard-$i.db"
mkdir -p "$opt_workspace/extract"
db=
temp_beside db "$out"
echo "$fb_name: shard $i: $(wc -l < "$list") images -> $out"
"$colmap" feature_extractor --database_path "$db" --image_path "$opt_image_path" \
  --image_list_path "$list" "--$prefix.use_gpu" 0 "--$prefix.num_threads" "$(job_threads)" \
  "${extra[@]}"
mv -f "$db" "$out"
