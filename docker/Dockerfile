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
# torch first, from the CPU index, so that no CUDA build is pulled (README: torch).
RUN pip install "torch==2.13.0" --index-url https://download.pytorch.org/whl/cpu \
    && pip install ".[dev]"
USER lander
ENTRYPOINT ["lander"]
CMD ["--help"]
