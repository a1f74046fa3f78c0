# Render a synthgen dataset as a Kubernetes Indexed Job into one shared volume.
#
#   kubectl apply -f scripts/k8s/render-job.yaml
#   kubectl wait --for=condition=complete --timeout=48h job/synthgen-render
#   kubectl apply -f scripts/k8s/index-job.yaml      # then: synthgen index, in the cluster
#
# Each pod gets JOB_COMPLETION_INDEX (0 … completions-1) from Kubernetes; synthgen needs the
# task count as well, which is SYNTHGEN_SHARD_COUNT below and must equal `completions`.
# Pod i renders the sequences s with s % completions == i. A pod that fails is retried
# (backoffLimitPerIndex) and resumes: its finished shards are checked and skipped.
# The volume must be shared by all pods (ReadWriteMany: NFS, CephFS, Lustre, …) and
# support hard links (all of those do): the first pod publishes dataset.json with one.
apiVersion: batch/v1
kind: Job
metadata:
  name: synthgen-render
spec:
  completionMode: Indexed
  completions: 16          # number of tasks; keep equal to SYNTHGEN_SHARD_COUNT
  parallelism: 16          # pods at once
  backoffLimitPerIndex: 3
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: render
          # Built by scripts/container/Containerfile (its `optix` target for GPU nodes, with
          # resources.limits nvidia.com/gpu: 1) and pushed to your registry.
          image: registry.example.com/synthgen:latest
          command: ["synthgen", "render", "--out", "/data/dataset", "--frames", "1M"]
          env:
            - name: SYNTHGEN_SHARD_COUNT
              value: "16"
          resources:
            requests: { cpu: "8", memory: 16Gi }
            limits: { memory: 16Gi }
          volumeMounts:
            - { name: data, mountPath: /data }
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: synthgen-data   # a ReadWriteMany claim
