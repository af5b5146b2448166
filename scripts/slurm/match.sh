#!/usr/bin/env bash
#SBATCH --job-name=fb-match
#SBATCH --cpus-per-task=4
# Step 4 (docs/slurm.md), one job array task per shard: shard I of N of the pairs of
# WORKSPACE/database.db (read only) matched into WORKSPACE/matches/shard-I.bin
# (colmap_boost match --num_shards; the file appears only when complete).
set -euo pipefail
lib="${FB_SLURM_DIR:-$(dirname "$0")}/lib.sh"
[ -f "$lib" ] || { echo "$0: cannot find $lib; set FB_SLURM_DIR to scripts/slurm" >&2; exit 2; }
# shellcheck source=lib.sh
source "$lib"

opt_workspace='' opt_num_shards='' opt_shard_index=''
opt_colmap_boost_path=colmap_boost
opt_match_type=exhaustive
opt_match_list_path=''
opt_raw_feature=sift
opt_match_args=''
parse_options workspace num_shards shard_index colmap_boost_path match_type match_list_path \
  raw_feature match_args -- "$@"
require workspace num_shards
i=$(shard_index)
boost=$(need_tool colmap_boost "$opt_colmap_boost_path")
db="$opt_workspace/database.db"
[ -f "$db" ] || die "no database '$db' (did boost fail?)"
args=(--match_type "$opt_match_type" --raw_feature "$opt_raw_feature")
[ -z "$opt_match_list_path" ] || args+=(--match_list_path "$opt_match_list_path")
read -r -a extra <<< "$opt_match_args"
mkdir -p "$opt_workspace/matches"
"$boost" match --database_path "$db" --num_shards "$opt_num_shards" --shard_index "$i" \
  --output_path "$opt_workspace/matches/shard-$i.bin" --num_threads "$(job_threads)" \
  "${args[@]}" "${extra[@]}"
