#!/usr/bin/env bash
#SBATCH --job-name=fb-mapper
#SBATCH --cpus-per-task=4
# Step 6 (docs/slurm.md): COLMAP's incremental mapper on WORKSPACE/database.db into
# WORKSPACE/sparse (written beside it and moved into place when the mapper is done), then
# model_analyzer's statistics of each model. As colmap_boost pipeline does, models of 3 images
# are kept unless --mapper_args sets --Mapper.min_model_size.
set -euo pipefail
lib="${FB_SLURM_DIR:-$(dirname "$0")}/lib.sh"
[ -f "$lib" ] || { echo "$0: cannot find $lib; set FB_SLURM_DIR to scripts/slurm" >&2; exit 2; }
# shellcheck source=lib.sh
source "$lib"

opt_workspace='' opt_image_path=''
opt_colmap_path=${COLMAP_EXE:-colmap}
opt_mapper_args=''
parse_options workspace image_path colmap_path mapper_args -- "$@"
require workspace image_path
colmap=$(need_tool COLMAP "$opt_colmap_path")
db="$opt_workspace/database.db"
[ -f "$db" ] || die "no database '$db' (did boost fail?)"
read -r -a extra <<< "$opt_mapper_args"
[[ " $opt_mapper_args " == *" --Mapper.min_model_size "* ]] ||
  extra=(--Mapper.min_model_size 3 "${extra[@]}")
out="$opt_workspace/sparse"
sparse=
temp_beside sparse "$out"
mkdir -p "$sparse"
"$colmap" mapper --database_path "$db" --image_path "$opt_image_path" --output_path "$sparse" \
  --Mapper.num_threads "$(job_threads)" "${extra[@]}"
compgen -G "$sparse/*/" > /dev/null || die "colmap mapper reconstructed no model from '$db'"
rm -rf "$out"
mv "$sparse" "$out"
for model in "$out"/*/; do
  echo "$fb_name: model $model"
  "$colmap" model_analyzer --path "$model" 2>&1 | grep -E "Registered images|Points|reprojection" ||
    true
done
