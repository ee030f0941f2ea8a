# A flexloop study on Kubernetes: an Indexed Job runs its N shards, one pod per index, and a
# second Job merges them into the report. Three documents, applied by their step label:
#
#   kubectl apply -f study-indexed-job.yaml -l flexloop.study/step=volume   # once
#   kubectl apply -f study-indexed-job.yaml -l flexloop.study/step=shards
#   kubectl wait --for=condition=complete job/flexloop-study-shards --timeout=24h
#   kubectl apply -f study-indexed-job.yaml -l flexloop.study/step=merge
#   kubectl wait --for=condition=complete job/flexloop-study-merge --timeout=1h
#
# The report is then in the volume: /results/<kind>.md, .json, .html and the figures, the same
# bytes as `flexloop study STUDY.toml` run unsharded on one machine.
#
# The contract (checked by tests/study_shards.rs without a cluster):
# - Kubernetes gives each pod its index in JOB_COMPLETION_INDEX but not the count, so the count
#   is passed as --shards and must equal `completions`: pod K runs the study's runs i with
#   i mod N == K into /results/<kind>-shard-K-of-N.jsonl.
# - Indexes run in any order and at any parallelism. A pod that is cut (evicted, preempted, its
#   node lost, or a container restarted by restartPolicy: OnFailure) is run again for the same
#   index and resumes from the runs it had written (a hidden .partial file beside the shard
#   file); a finished shard is left as it is when its index runs again.
# - The merge refuses a missing shard, a shard present twice, and a shard of another (or an
#   edited) study, naming the file and the fix; nothing is written then.
#
# Replace the image (one holding the flexloop binary and the repository's scenes/ and tests/data/
# at /opt/flexloop; the study file names its scene relative to itself), the study file, and N in
# the three places marked N. The volume must be ReadWriteMany (NFS, CephFS, a cloud file store)
# when the shards' pods may land on several nodes.
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: flexloop-study-results
  labels:
    flexloop.study/step: volume
spec:
  accessModes: [ReadWriteMany]
  resources:
    requests:
      storage: 1Gi
---
apiVersion: batch/v1
kind: Job
metadata:
  name: flexloop-study-shards
  labels:
    flexloop.study/step: shards
spec:
  completionMode: Indexed
  completions: 4 # N: the shard count
  parallelism: 4 # how many shards run at once (any number up to N)
  backoffLimit: 8 # retries over all indexes; a retried index resumes its shard
  template:
    metadata:
      labels:
        flexloop.study/step: shards
    spec:
      restartPolicy: OnFailure
      containers:
        - name: shard
          image: registry.example.org/flexloop:latest
          workingDir: /opt/flexloop
          # $(CPUS) is the container's CPU limit (below): the runs of a shard use its CPUs.
          command:
            - flexloop
            - study
            - tests/data/study-robustness-small.toml
            - --shards
            - "4" # N, = completions
            - --out
            - /results
            - --jobs
            - $(CPUS)
          env:
            - name: CPUS
              valueFrom:
                resourceFieldRef:
                  resource: limits.cpu
                  divisor: "1"
          resources:
            requests:
              cpu: "4"
              memory: 2Gi
            limits:
              cpu: "4"
              memory: 2Gi
          volumeMounts:
            - name: results
              mountPath: /results
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: flexloop-study-results
---
# The merge: checks that shards 0 to N-1 are each in /results once, of the same study, and
# writes the report there. Apply it once the shards' Job is complete (`kubectl wait` above); a
# merge started early fails, naming the missing shards, and writes nothing.
apiVersion: batch/v1
kind: Job
metadata:
  name: flexloop-study-merge
  labels:
    flexloop.study/step: merge
spec:
  completions: 1
  backoffLimit: 0
  template:
    metadata:
      labels:
        flexloop.study/step: merge
    spec:
      restartPolicy: Never
      containers:
        - name: merge
          image: registry.example.org/flexloop:latest
          workingDir: /opt/flexloop
          command: [flexloop, study, merge, /results]
          resources:
            requests:
              cpu: "1"
              memory: 1Gi
          volumeMounts:
            - name: results
              mountPath: /results
      volumes:
        - name: results
          persistentVolumeClaim:
            claimName: flexloop-study-results
