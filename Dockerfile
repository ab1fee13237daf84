# The project's image for compose.yaml: the `swarm` CLI and its dependencies (rerun's CLI
# and web viewer come with rerun-sdk).
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml setup.py README.md ./
COPY agent ./agent
COPY world ./world
COPY ground_station ./ground_station
COPY engine ./engine
COPY swarm ./swarm
COPY swarm_protocol ./swarm_protocol
COPY scenarios ./scenarios
COPY missions ./missions
# gcc for the compiled modules (setup.py: _world_dynamics and _agent_dense, required;
# _agent_native, optional), removed once the project is installed
RUN apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev \
    && pip install --no-cache-dir . \
    && apt-get purge -y --auto-remove gcc libc6-dev && rm -rf /var/lib/apt/lists/* \
    && python -c "import _world_dynamics, _agent_dense, _agent_native" && mkdir -p /runs
ENV PYTHONUNBUFFERED=1
CMD ["swarm", "--help"]
