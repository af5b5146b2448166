# The matching step of docs/slurm.md on Kubernetes: an Indexed Job whose pods are the shards
# (JOB_COMPLETION_INDEX = --shard_index), all reading one boosted database from a shared volume
# and writing their shard files beside it. Then one `colmap_boost import_matches` (a plain Job or
# a shell) merges and verifies them, as scripts/slurm/import_verify.sh does.
#
# NOT TESTED here: CI tests the Slurm scripts on a real one-machine Slurm cluster
# (tests/slurm/run_slurm_chain_test.sh), not this manifest. Adapt before use: the image (any
# image holding colmap_boost and its models, e.g. built from this repository), the claim name
# of a ReadWriteMany volume holding WORKSPACE/database.db, the shard count (completions and
# parallelism and --num_shards must agree), and the resources.
#
#   kubectl apply -f scripts/k8s/match-indexed-job.yaml
#   kubectl wait --for=condition=complete --timeout=24h job/featurebooster-match
apiVersion: batch/v1
kind: Job
metadata:
  name: featurebooster-match
spec:
  completionMode: Indexed
  completions: 8            # = --num_shards
  parallelism: 8
  backoffLimit: 2           # a failed shard is retried; its file appears only when complete
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: match
          image: registry.example.org/featurebooster:latest  # holds /usr/local/bin/colmap_boost
          command: ["/bin/sh", "-c"]
          args:
            - >-
              mkdir -p /workspace/matches &&
              exec colmap_boost match
              --database_path /workspace/database.db
              --num_shards 8
              --shard_index "$JOB_COMPLETION_INDEX"
              --output_path "/workspace/matches/shard-$JOB_COMPLETION_INDEX.bin"
              --num_threads 4
          env:
            - name: FEATUREBOOSTER_MODEL_PATH  # where the image keeps models/, if not installed
              value: /opt/featurebooster/models
          resources:
            requests: {cpu: "4", memory: 4Gi}
            limits: {cpu: "4", memory: 8Gi}
          volumeMounts:
            - name: workspace
              mountPath: /workspace
      volumes:
        - name: workspace
          persistentVolumeClaim:
            claimName: featurebooster-workspace  # ReadWriteMany (NFS, CephFS, ...)
