#!/usr/bin/env bash
#SBATCH --job-name=fb-boost
#SBATCH --cpus-per-task=4
# Step 3 (docs/slurm.md): WORKSPACE/merged.db boosted with --model into WORKSPACE/database.db
# (merged.db stays as extracted). One job: boosting is per image and cheap beside matching.
# --model sift or rootsift copies the database unboosted (match then matches raw SIFT).
set -euo pipefail
lib="${FB_SLURM_DIR:-$(dirname "$0")}/lib.sh"
[ -f "$lib" ] || { echo "$0: cannot find $lib; set FB_SLURM_DIR to scripts/slurm" >&2; exit 2; }
# shellcheck source=lib.sh
source "$lib"

opt_workspace='' opt_model=''
opt_colmap_boost_path=colmap_boost
opt_backend=fast
parse_options workspace model colmap_boost_path backend -- "$@"
require workspace model
boost=$(need_tool colmap_boost "$opt_colmap_boost_path")
in="$opt_workspace/merged.db"
out="$opt_workspace/database.db"
[ -f "$in" ] || die "no merged database '$in' (did merge fail?)"
rm -f "$out"
if [ "$opt_model" = sift ] || [ "$opt_model" = rootsift ]; then
  db=
  temp_beside db "$out"
  cp "$in" "$db"
  mv "$db" "$out"
  echo "$fb_name: --model $opt_model: $out holds the merged SIFT as extracted"
else
  # boost --output_database_path writes a temporary file and renames it when complete.
  "$boost" boost --database_path "$in" --output_database_path "$out" --model "$opt_model" \
    --backend "$opt_backend" --num_threads "$(job_threads)"
fi
