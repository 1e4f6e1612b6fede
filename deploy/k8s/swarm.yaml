# A swarm run on Kubernetes: a Zenoh router (mutual TLS + user/password) behind a Service, the
# environment (Deployment), N agents (StatefulSet: agent id = pod ordinal) and the coordinator
# (Job). Every message is also authenticated: the coordinator alone holds the run's master
# secret, the env and the agents their roles' credentials. Make the material as in
# deploy/README.md (router certificate for the Service's names), then, in the namespace:
#
#   deploy/certs/make-certs.sh site/certs swarm-router swarm-router.NAMESPACE.svc swarm-router.NAMESPACE.svc.cluster.local
#   swarm secret site/run.secret
#   kubectl create secret generic swarm-run-secret --from-file=run.secret=site/run.secret
#   for role in env agent/0 agent/1 agent/2 agent/3 agent/4; do
#     swarm credentials issue --secret-file site/run.secret --run demo --agents 5 --role $role -o site/$(echo $role | tr / -).cred
#   done
#   kubectl create secret generic swarm-env-credentials --from-file=env.cred=site/env.cred
#   kubectl create secret generic swarm-agent-credentials --from-file=site/agent-0.cred --from-file=site/agent-1.cred --from-file=site/agent-2.cred --from-file=site/agent-3.cred --from-file=site/agent-4.cred
#   kubectl create secret generic swarm-tls-router --from-file=site/certs/ca.pem --from-file=site/certs/router.pem --from-file=site/certs/router-key.pem
#   kubectl create secret generic swarm-tls-client --from-file=site/certs/ca.pem --from-file=site/certs/client.pem --from-file=site/certs/client-key.pem
#   kubectl create secret generic swarm-zenoh-users --from-file=users.txt=site/users.txt
#   kubectl create secret generic swarm-zenoh-client --from-file=client-tls.json5=site/client-tls.json5
#   kubectl create configmap swarm-zenoh-router --from-file=deploy/zenoh/router-tls.json5
#   kubectl apply -f deploy/k8s/swarm.yaml
#   kubectl logs -f job/swarm-coordinator
#
# The image is deploy/Dockerfile's (push it where the cluster can pull it, set `image:`).
# RUN_ID and the agent count appear twice: the agents' `replicas` and the coordinator's --agents.
# Secrets are mounted group-readable for fsGroup 10001; the wrappers copy the secret or the
# credentials to a memory volume as mode 0400, since `swarm` refuses a file others may read.
# One StatefulSet cannot mount a different Secret in each pod: every agent pod mounts the
# credentials of all agents and its wrapper uses its own. For strict role separation (a
# compromised agent pod holding no other agent's credentials) run one Deployment per agent,
# each with a Secret of its own agent-I.cred. The env's state (its checkpoints, which a
# recovery restores) lives on a PersistentVolumeClaim, so a rescheduled env pod resumes.
# After the run the agents exit 0 and Kubernetes restarts them (StatefulSets always restart):
# delete the workloads when the Job is complete (kubectl delete -f deploy/k8s/swarm.yaml).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: swarm-router
  labels: {app.kubernetes.io/name: consensus-swarm, app.kubernetes.io/component: router}
spec:
  replicas: 1
  selector:
    matchLabels: {app.kubernetes.io/name: consensus-swarm, app.kubernetes.io/component: router}
  template:
    metadata:
      labels: {app.kubernetes.io/name: consensus-swarm, app.kubernetes.io/component: router}
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: router
          image: consensus-swarm:latest
          workingDir: /etc/swarm
          args: [router, --listen, "tls/0.0.0.0:7447", --zenoh-config, /etc/swarm/zenoh/router-tls.json5]
          ports:
            - {name: zenoh, containerPort: 7447, protocol: TCP}
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: certs, mountPath: /etc/swarm/certs, readOnly: true}
            - {name: zenoh, mountPath: /etc/swarm/zenoh, readOnly: true}
            - {name: users, mountPath: /etc/swarm/users.txt, subPath: users.txt, readOnly: true}
      volumes:
        - name: certs
          secret: {secretName: swarm-tls-router, defaultMode: 0440}
        - name: zenoh
          configMap: {name: swarm-zenoh-router}
        - name: users
          secret: {secretName: swarm-zenoh-users, defaultMode: 0440}
---
apiVersion: v1
kind: Service
metadata:
  name: swarm-router
  labels: {app.kubernetes.io/name: consensus-swarm, app.kubernetes.io/component: router}
spec:
  selector: {app.kubernetes.io/name: consensus-swarm, app.kubernetes.io/component: router}
  ports:
    - {name: zenoh, port: 7447, targetPort: zenoh, protocol: TCP}
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: swarm-env
  labels: {app.kubernetes.io/name: consensus-swarm, app.kubernetes.io/component: env}
spec:
  replicas: 1
  strategy: {type: Recreate}
  selector:
    matchLabels: {app.kubernetes.io/name: consensus-swarm, app.kubernetes.io/component: env}
  template:
    metadata:
      labels: {app.kubernetes.io/name: consensus-swarm, app.kubernetes.io/component: env}
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: env
          image: consensus-swarm:latest
          workingDir: /etc/swarm
          env:
            - {name: RUN_ID, value: demo}
          command: ["/bin/sh", "-c"]
          args:
            - |
              umask 077 && cp /etc/swarm/credentials/env.cred /run/swarm/credentials &&
              exec swarm env --connect tls/swarm-router:7447 --run "$RUN_ID" --credentials /run/swarm/credentials --zenoh-config /etc/swarm/client/client-tls.json5 --state-dir /var/lib/swarm/state --join-timeout 600
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: certs, mountPath: /etc/swarm/certs, readOnly: true}
            - {name: zenoh-client, mountPath: /etc/swarm/client, readOnly: true}
            - {name: credentials, mountPath: /etc/swarm/credentials, readOnly: true}
            - {name: secret-copy, mountPath: /run/swarm}
            - {name: state, mountPath: /var/lib/swarm/state}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: certs
          secret: {secretName: swarm-tls-client, defaultMode: 0440}
        - name: zenoh-client
          secret: {secretName: swarm-zenoh-client, defaultMode: 0440}
        - name: credentials
          secret: {secretName: swarm-env-credentials, defaultMode: 0440}
        - name: secret-copy
          emptyDir: {medium: Memory, sizeLimit: 1Mi}
        - name: tmp
          emptyDir: {}
        - name: state
          persistentVolumeClaim: {claimName: swarm-env-state}
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: swarm-env-state
  labels: {app.kubernetes.io/name: consensus-swarm, app.kubernetes.io/component: env}
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests: {storage: 1Gi}
---
# Headless Service: the StatefulSet's required governing service (the agents listen on nothing).
apiVersion: v1
kind: Service
metadata:
  name: swarm-agent
  labels: {app.kubernetes.io/name: consensus-swarm, app.kubernetes.io/component: agent}
spec:
  clusterIP: None
  selector: {app.kubernetes.io/name: consensus-swarm, app.kubernetes.io/component: agent}
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: swarm-agent
  labels: {app.kubernetes.io/name: consensus-swarm, app.kubernetes.io/component: agent}
spec:
  serviceName: swarm-agent
  replicas: 5                       # = the coordinator's --agents
  podManagementPolicy: Parallel
  selector:
    matchLabels: {app.kubernetes.io/name: consensus-swarm, app.kubernetes.io/component: agent}
  template:
    metadata:
      labels: {app.kubernetes.io/name: consensus-swarm, app.kubernetes.io/component: agent}
    spec:
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: agent
          image: consensus-swarm:latest
          workingDir: /etc/swarm
          env:
            - {name: RUN_ID, value: demo}
          # Pods are swarm-agent-0, swarm-agent-1, ...: the agent id is the ordinal after the last "-".
          # A restarted pod keeps its ordinal and its state volume, and rejoins the run as that agent.
          command: ["/bin/sh", "-c"]
          args:
            - |
              umask 077 && cp "/etc/swarm/credentials/agent-${HOSTNAME##*-}.cred" /run/swarm/credentials &&
              exec swarm agent --id "${HOSTNAME##*-}" --connect tls/swarm-router:7447 --run "$RUN_ID" --credentials /run/swarm/credentials --zenoh-config /etc/swarm/client/client-tls.json5 --state-dir /var/lib/swarm/state --join-timeout 600
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: certs, mountPath: /etc/swarm/certs, readOnly: true}
            - {name: zenoh-client, mountPath: /etc/swarm/client, readOnly: true}
            - {name: credentials, mountPath: /etc/swarm/credentials, readOnly: true}
            - {name: secret-copy, mountPath: /run/swarm}
            - {name: state, mountPath: /var/lib/swarm/state}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: certs
          secret: {secretName: swarm-tls-client, defaultMode: 0440}
        - name: zenoh-client
          secret: {secretName: swarm-zenoh-client, defaultMode: 0440}
        - name: credentials
          secret: {secretName: swarm-agent-credentials, defaultMode: 0440}
        - name: secret-copy
          emptyDir: {medium: Memory, sizeLimit: 1Mi}
        - name: tmp
          emptyDir: {}
  volumeClaimTemplates:
    - metadata:
        name: state
      spec:
        accessModes: [ReadWriteOnce]
        resources:
          requests: {storage: 1Gi}
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: swarm-runs
  labels: {app.kubernetes.io/name: consensus-swarm, app.kubernetes.io/component: coordinator}
spec:
  accessModes: [ReadWriteOnce]
  resources:
    requests: {storage: 5Gi}
---
apiVersion: batch/v1
kind: Job
metadata:
  name: swarm-coordinator
  labels: {app.kubernetes.io/name: consensus-swarm, app.kubernetes.io/component: coordinator}
spec:
  backoffLimit: 0
  template:
    metadata:
      labels: {app.kubernetes.io/name: consensus-swarm, app.kubernetes.io/component: coordinator}
    spec:
      restartPolicy: Never
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile: {type: RuntimeDefault}
      containers:
        - name: coordinator
          image: consensus-swarm:latest
          workingDir: /etc/swarm
          env:
            - {name: RUN_ID, value: demo}
          # --spawn none: the env and the agents are the workloads above; it waits for them to join.
          command: ["/bin/sh", "-c"]
          args:
            - |
              umask 077 && cp /etc/swarm/run-secret/run.secret /run/swarm/run.secret &&
              exec swarm run --agents 5 --episodes 200 --connect tls/swarm-router:7447 --spawn none --run-id "$RUN_ID" --secret-file /run/swarm/run.secret --zenoh-config /etc/swarm/client/client-tls.json5 --join-timeout 600 --out "/var/lib/swarm/runs/$RUN_ID" --no-progress
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities: {drop: [ALL]}
          volumeMounts:
            - {name: certs, mountPath: /etc/swarm/certs, readOnly: true}
            - {name: zenoh-client, mountPath: /etc/swarm/client, readOnly: true}
            - {name: run-secret, mountPath: /etc/swarm/run-secret, readOnly: true}
            - {name: secret-copy, mountPath: /run/swarm}
            - {name: runs, mountPath: /var/lib/swarm/runs}
            - {name: tmp, mountPath: /tmp}
      volumes:
        - name: certs
          secret: {secretName: swarm-tls-client, defaultMode: 0440}
        - name: zenoh-client
          secret: {secretName: swarm-zenoh-client, defaultMode: 0440}
        - name: run-secret
          secret: {secretName: swarm-run-secret, defaultMode: 0440}
        - name: secret-copy
          emptyDir: {medium: Memory, sizeLimit: 1Mi}
        - name: tmp
          emptyDir: {}
        - name: runs
          persistentVolumeClaim: {claimName: swarm-runs}
