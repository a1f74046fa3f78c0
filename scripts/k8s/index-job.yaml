# Index the dataset rendered by render-job.yaml, once that Job has completed:
#   kubectl wait --for=condition=complete --timeout=48h job/synthgen-render
#   kubectl apply -f scripts/k8s/index-job.yaml
apiVersion: batch/v1
kind: Job
metadata:
  name: synthgen-index
spec:
  backoffLimit: 1
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: index
          image: registry.example.com/synthgen:latest
          command: ["synthgen", "index", "/data/dataset", "--require-complete"]
          volumeMounts:
            - { name: data, mountPath: /data }
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: synthgen-data
