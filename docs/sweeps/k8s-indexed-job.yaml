# A Kestrel sweep as a Kubernetes Indexed Job: each pod runs one shard, its index from the
# JOB_COMPLETION_INDEX the Job sets, the shard count from SWEEP_SHARDS (keep it equal to
# `completions`). Each shard writes into its own folder of a shared volume; merge them after
# the Job completes (docs/sweeps.md):
#
#   kubectl apply -f docs/sweeps/k8s-indexed-job.yaml
#   kubectl wait --for=condition=complete job/kestrel-sweep --timeout=1h
#   sitl sweep merge /sweeps/robustness/shard-* --out /sweeps/robustness/merged
#
# The image is one you build with the workspace in /kestrel and `sitl` in /kestrel/target/release.
apiVersion: batch/v1
kind: Job
metadata:
  name: kestrel-sweep
spec:
  completionMode: Indexed
  completions: 16
  parallelism: 16
  backoffLimit: 4
  template:
    spec:
      restartPolicy: OnFailure
      containers:
        - name: sweep
          image: registry.example.com/kestrel:latest
          workingDir: /kestrel
          env:
            - name: SWEEP_SHARDS
              value: "16"
          command: ["/bin/sh", "-c"]
          args:
            - >-
              target/release/sitl sweep sweeps/robustness.toml
              --out /sweeps/robustness/shard-$JOB_COMPLETION_INDEX
          resources:
            requests:
              cpu: "2"
          volumeMounts:
            - name: results
              mountPath: /sweeps
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: kestrel-sweeps
