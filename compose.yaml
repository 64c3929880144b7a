# The ringmpc swarm in containers: one Zenoh router, the plant, one agent per surviving
# satellite and the Rerun recorder, all clients of the router over tcp/router:7447
# (containers have no multicast, so every endpoint is explicit).
#
#   docker compose build
#   docker compose up --scale agent=10     # scenarios/demo.toml: 12 satellites, 2 deorbited
#   RINGMPC_RUN=try2 docker compose up --scale agent=10
#
# Two hosts in a router mesh (profile "mesh"): router-b joins the router, and each agent-host
# container claims 5 satellites and flies them as 5 agents in one process, attached to
# router-b as a second host's agents would be:
#
#   docker compose --profile mesh up --scale agent=5 --scale agent-host=1
#
# The plant starts step 0 once every surviving satellite has claimed its agent (and the
# viewer is up). Outputs: swarm_traces.npz and recording.rrd in the named volume "results",
# under /results/<run id>. See docs/DEPLOY.md for several hosts.
name: ringmpc

services:
  router:
    # zenohd 1.x; the image's entrypoint passes these arguments to zenohd.
    image: eclipse/zenoh:1.10.1
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    ports:
      - "7447:7447/tcp" # only needed for agents outside this compose project

  plant:
    build: .
    image: ringmpc:local
    depends_on:
      - router
    command:
      - plant
      - --scenario
      - /app/scenarios/demo.toml
      - --run
      - ${RINGMPC_RUN:-demo}
      - --connect
      - tcp/router:7447
      - --out
      - /results/${RINGMPC_RUN:-demo}
      - --expect-viewer
    volumes:
      - results:/results

  agent:
    # Scales: docker compose up --scale agent=N, N = surviving satellites. No --sat: each
    # agent claims an unassigned satellite from the plant.
    build: .
    image: ringmpc:local
    depends_on:
      - router
    command:
      - agent
      - --scenario
      - /app/scenarios/demo.toml
      - --run
      - ${RINGMPC_RUN:-demo}
      - --connect
      - tcp/router:7447

  router-b:
    # a second host's router, joined to the first: a mesh (docs/DEPLOY.md, "Placement")
    profiles: ["mesh"]
    image: eclipse/zenoh:1.10.1
    command:
      ["--listen", "tcp/0.0.0.0:7447", "--connect", "tcp/router:7447", "--no-multicast-scouting"]
    depends_on:
      - router

  agent-host:
    # Scales too: each container claims --agents satellites (5 here) and hosts them
    profiles: ["mesh"]
    build: .
    image: ringmpc:local
    depends_on:
      - router-b
    command:
      - agent
      - --scenario
      - /app/scenarios/demo.toml
      - --run
      - ${RINGMPC_RUN:-demo}
      - --connect
      - tcp/router-b:7447
      - --agents
      - "5"

  viewer:
    build: .
    image: ringmpc:local
    depends_on:
      - router
    command:
      - viewer
      - --scenario
      - /app/scenarios/demo.toml
      - --run
      - ${RINGMPC_RUN:-demo}
      - --connect
      - tcp/router:7447
      - --out
      - /results/${RINGMPC_RUN:-demo}
    volumes:
      - results:/results

volumes:
  results:
