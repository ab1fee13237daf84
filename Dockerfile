# The project's image for compose.yaml: the `swarm` CLI and its dependencies (rerun's CLI
# and web viewer come with rerun-sdk).
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY agent ./agent
COPY world ./world
COPY ground_station ./ground_station
COPY swarm ./swarm
COPY swarm_protocol ./swarm_protocol
COPY scenarios ./scenarios
COPY missions ./missions
RUN pip install --no-cache-dir . && mkdir -p /runs
ENV PYTHONUNBUFFERED=1
CMD ["swarm", "--help"]
