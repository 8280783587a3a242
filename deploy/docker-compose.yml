# A local cluster on one box, secure by default: the replay server is the TLS router
# with user/password authentication and the access control of zenoh/acl.json5; the
# learner signs its weights, the workers verify them. Every container runs as uid 1000.
#   deploy/build-image.sh && deploy/make-secrets.sh deploy/secrets
#   docker-compose -f deploy/docker-compose.yml up
# Each worker has its own credentials and id (the ACL binds one to the other): to add
# one, copy a worker service and add its user to zenoh/acl.json5 and the secrets.
version: "3.8"
x-role: &role
  image: navrl:latest
  user: "1000:1000"
  working_dir: /secrets
  volumes:
    - ./secrets:/secrets:ro
services:
  replay:
    <<: *role
    command: ["replay-server", "--zenoh-config", "/work/zenoh/acl.json5", "--listen", "tls/0.0.0.0:7447", "--data-dir", "/data", "--id", "replay-0"]
    volumes:
      - ./secrets:/secrets:ro
      - replay-data:/data
    stop_grace_period: 20s
  learner:
    <<: *role
    env_file: [./secrets/learner.env]
    command: ["learner", "--zenoh-config", "/work/zenoh/client.json5", "--connect", "tls/replay:7447", "--run-dir", "/runs/compose", "--id", "learner-0", "--weights-key", "/secrets/weights.key"]
    volumes:
      - ./secrets:/secrets:ro
      - runs:/runs
    depends_on: [replay]
    stop_grace_period: 30s
  worker1: &worker
    <<: *role
    env_file: [./secrets/w1.env]
    command: ["worker", "--id", "w1", "--zenoh-config", "/work/zenoh/client.json5", "--connect", "tls/replay:7447", "--weights-public-key", "/secrets/weights.key.pub"]
    depends_on: [replay]
    stop_grace_period: 10s
  worker2:
    <<: *worker
    env_file: [./secrets/w2.env]
    command: ["worker", "--id", "w2", "--zenoh-config", "/work/zenoh/client.json5", "--connect", "tls/replay:7447", "--weights-public-key", "/secrets/weights.key.pub"]
  worker3:
    <<: *worker
    env_file: [./secrets/w3.env]
    command: ["worker", "--id", "w3", "--zenoh-config", "/work/zenoh/client.json5", "--connect", "tls/replay:7447", "--weights-public-key", "/secrets/weights.key.pub"]
volumes:
  replay-data:
  runs:
