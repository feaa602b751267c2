# The singulate stack. `singulate up` reads this file and runs every service labelled
# singulate.kind=service as a local process (with "python" meaning the project's interpreter and
# its own loopback router and Rerun sink); with Docker, `docker compose up` runs the same
# commands in containers. Docker is not exercised in CI.
name: singulate

x-service-env: &service-env
  SINGULATE_ZENOH_MODE: client
  SINGULATE_ZENOH_CONNECT: tcp/router:7447
  SINGULATE_NAMESPACE: singulate
  SINGULATE_RERUN_URL: rerun+http://rerun:9876/proxy

services:
  router:
    build: .
    image: singulate:latest
    command: ["python", "-m", "singulate.router", "--listen", "tcp/0.0.0.0:7447"]
    labels:
      singulate.kind: router
    networks: [singulate]

  rerun:
    image: singulate:latest
    command: ["rerun", "--serve-grpc", "--port", "9876", "--bind", "0.0.0.0", "--save", "/runs/recording.rrd"]
    labels:
      singulate.kind: rerun
    volumes: ["./runs:/runs"]
    ports: ["127.0.0.1:9876:9876"]
    networks: [singulate]

  simrobot:
    image: singulate:latest
    command: ["python", "-m", "services.simrobot"]
    environment: *service-env
    depends_on: [router, rerun]
    labels:
      singulate.kind: service
      singulate.role: simrobot
    networks: [singulate]

  perception:
    image: singulate:latest
    command: ["python", "-m", "services.perception"]
    environment: *service-env
    depends_on: [router, rerun]
    labels:
      singulate.kind: service
      singulate.role: perception
    networks: [singulate]

  planner:
    image: singulate:latest
    command: ["python", "-m", "services.planner"]
    environment: *service-env
    depends_on: [router, rerun]
    labels:
      singulate.kind: service
      singulate.role: planner
    networks: [singulate]

  ranker:
    image: singulate:latest
    command: ["python", "-m", "services.ranker"]
    environment:
      <<: *service-env
      SINGULATE_RANKER: ${SINGULATE_RANKER:-baseline}          # singulate up --ranker NAME
      SINGULATE_RANKER_WEIGHTS: ${SINGULATE_RANKER_WEIGHTS:-}  # singulate up --weights FILE
    depends_on: [router, rerun]
    labels:
      singulate.kind: service
      singulate.role: ranker
    networks: [singulate]

  orchestrator:
    image: singulate:latest
    command: ["python", "-m", "services.orchestrator"]
    environment: *service-env
    depends_on: [router, rerun]
    labels:
      singulate.kind: service
      singulate.role: orchestrator
    networks: [singulate]

  # privileged (reads ground truth): counterfactual labels beside the lane's simrobot, for
  # `singulate collect --lanes auto`; started by `singulate up --labeller` or `--profile collect`
  labeller:
    image: singulate:latest
    command: ["python", "-m", "privileged.labeller"]
    environment: *service-env
    depends_on: [router]
    profiles: [collect]
    labels:
      singulate.kind: labeller
      singulate.role: labeller
    networks: [singulate]

  # lanes for `bench --lanes auto` and `collect --lanes auto`: each replica is one whole lane
  # (the five services above, under NS-lane<i>, i the lowest index no lane holds);
  # `docker compose --profile lanes up router lane` (`singulate up --lanes N` does the same here)
  lane:
    image: singulate:latest
    command: ["python", "-m", "singulate.cli", "lane", "--connect", "tcp/router:7447", "--ranker", "cnn"]
    environment: *service-env
    depends_on: [router]
    profiles: [lanes]
    deploy:
      replicas: 3
    labels:
      singulate.kind: lane
    networks: [singulate]

networks:
  singulate:
    internal: false
