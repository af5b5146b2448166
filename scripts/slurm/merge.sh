#!/usr/bin/env bash
#SBATCH --job-name=fb-merge
#SBATCH --cpus-per-task=1
# Step 2 (docs/slurm.md): the shard databases WORKSPACE/extract/shard-0.db .. shard-(N-1).db
# merged, in shard order, into WORKSPACE/merged.db by a chain of COLMAP database_mergers. The
# merger numbers images (and cameras) anew, first database first: with the lists dealt in name
# order, images get the ids one extraction in name order would give them.
set -euo pipefail
lib="${FB_SLURM_DIR:-$(dirname "$0")}/lib.sh"
[ -f "$lib" ] || { echo "$0: cannot find $lib; set FB_SLURM_DIR to scripts/slurm" >&2; exit 2; }
# shellcheck source=lib.sh
source "$lib"

opt_workspace='' opt_num_shards=''
opt_colmap_path=${COLMAP_EXE:-colmap}
parse_options workspace num_shards colmap_path -- "$@"
require workspace num_shards
[[ $opt_num_shards =~ ^[1-9][0-9]*$ ]] || die "--num_shards must be a positive integer"
colmap=$(need_tool COLMAP "$opt_colmap_path")
for ((i = 0; i < opt_num_shards; ++i)); do
  [ -f "$opt_workspace/extract/shard-$i.db" ] ||
    die "shard database '$opt_workspace/extract/shard-$i.db' is missing (did extract fail?)"
done

out="$opt_workspace/merged.db"
acc='' next=''
temp_beside acc "$out"
cp "$opt_workspace/extract/shard-0.db" "$acc"
for ((i = 1; i < opt_num_shards; ++i)); do
  temp_beside next "$out"
  "$colmap" database_merger --database_path1 "$acc" \
    --database_path2 "$opt_workspace/extract/shard-$i.db" --merged_database_path "$next"
  rm -f "$acc"
  acc=$next
done
mv -f "$acc" "$out"
echo "$fb_name: merged $opt_num_shards shard databases into $out"
