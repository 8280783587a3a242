# A local cluster on one box: replay server (Zenoh router), learner, and workers.
#   deploy/build-image.sh
#   docker-compose -f deploy/docker-compose.yml up --scale worker=4
# Results land in ./runs-compose (learner) and ./replay-compose (replay data).
version: "3.8"
services:
  replay:
    image: navrl:latest
    command: ["replay-server", "--listen", "tcp/0.0.0.0:7447", "--data-dir", "/data", "--id", "replay-0"]
    volumes:
      - ./replay-compose:/data
    stop_grace_period: 20s
  learner:
    image: navrl:latest
    command: ["learner", "--connect", "tcp/replay:7447", "--run-dir", "/runs/compose", "--id", "learner-0"]
    volumes:
      - ./runs-compose:/runs
    depends_on: [replay]
    stop_grace_period: 30s
  worker:
    # One worker per container; ids come from the container's hostname, layouts are
    # sharded by that id, epochs by start time.
    image: navrl:latest
    command: ["worker", "--connect", "tcp/replay:7447"]
    depends_on: [replay]
    stop_grace_period: 10s
