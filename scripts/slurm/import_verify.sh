#!/usr/bin/env bash
#SBATCH --job-name=fb-import
#SBATCH --cpus-per-task=4
# Step 5 (docs/slurm.md): every shard file of WORKSPACE/matches merged into WORKSPACE/database.db
# in one transaction, then COLMAP's geometric verification (colmap_boost import_matches).
# --num_threads 1 makes the two-view geometries those of one unsharded match on one thread.
set -euo pipefail
lib="${FB_SLURM_DIR:-$(dirname "$0")}/lib.sh"
[ -f "$lib" ] || { echo "$0: cannot find $lib; set FB_SLURM_DIR to scripts/slurm" >&2; exit 2; }
# shellcheck source=lib.sh
source "$lib"

opt_workspace=''
opt_colmap_path=${COLMAP_EXE:-colmap}
opt_colmap_boost_path=colmap_boost
opt_num_threads=''
parse_options workspace colmap_path colmap_boost_path num_threads -- "$@"
require workspace
boost=$(need_tool colmap_boost "$opt_colmap_boost_path")
colmap=$(need_tool COLMAP "$opt_colmap_path")
db="$opt_workspace/database.db"
[ -f "$db" ] || die "no database '$db' (did boost fail?)"
[ -d "$opt_workspace/matches" ] ||
  die "no shard files in '$opt_workspace/matches' (did match fail?)"
"$boost" import_matches --database_path "$db" --input_path "$opt_workspace/matches" --verify 1 \
  --colmap_path "$colmap" --num_threads "${opt_num_threads:-$(job_threads)}"
