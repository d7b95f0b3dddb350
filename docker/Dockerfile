# CPU image of the platform, built from the project's own install.
#   docker build -f docker/Dockerfile -t lander-studies:cpu .
FROM python:3.11.7-slim-bookworm

ENV PIP_NO_CACHE_DIR=1 PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1
RUN apt-get update \
    && apt-get install -y --no-install-recommends build-essential \
    && rm -rf /var/lib/apt/lists/*
RUN useradd --create-home --uid 1000 lander
WORKDIR /home/lander/app
COPY --chown=lander:lander pyproject.toml README.md ./
COPY --chown=lander:lander lander ./lander
COPY --chown=lander:lander agents ./agents
COPY --chown=lander:lander studies ./studies
COPY --chown=lander:lander dashboards ./dashboards
COPY --chown=lander:lander cli ./cli
# torch first, so that its build is chosen (README: torch). Pass an index of CPU wheels,
#   docker build --build-arg TORCH_INDEX=URL ...
# so that no CUDA build is pulled; pip's configured index serves everything else.
ARG TORCH_INDEX=
RUN pip install "torch==2.13.0" ${TORCH_INDEX:+--extra-index-url "$TORCH_INDEX"} \
    && pip install ".[dev]"
USER lander
ENTRYPOINT ["lander"]
CMD ["--help"]
