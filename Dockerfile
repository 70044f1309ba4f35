# The embank design service: `embank serve` on port 8000, as a non-root user.
# Build: docker build -t embank .   Run with PostgreSQL: docker compose up (compose.yaml).
# Three stages, so that a change to the code rebuilds only a small layer: the dependencies
# in a venv (from pyproject.toml alone), the project's wheel, and the runtime with both.

FROM python:3.11-slim AS deps
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY pyproject.toml ./
RUN python -m venv /opt/embank \
 && /opt/embank/bin/pip install --upgrade pip \
 && python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" > /tmp/requirements.txt \
 && /opt/embank/bin/pip install -r /tmp/requirements.txt

FROM deps AS wheel
# embank/ and the area folders its symlinks point to (.dockerignore keeps the rest out)
COPY . ./
RUN /opt/embank/bin/pip wheel --no-deps -w /wheels .

FROM python:3.11-slim AS runtime
ENV PATH=/opt/embank/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    MALLOC_ARENA_MAX=2 \
    EMBANK_DATABASE_URL=sqlite:////data/embank.db
RUN useradd --system --uid 10001 --home-dir /data --create-home embank
COPY --from=deps /opt/embank /opt/embank
COPY --from=wheel /wheels /tmp/wheels
RUN /opt/embank/bin/pip install --no-cache-dir --no-deps --no-index /tmp/wheels/*.whl \
 && /opt/embank/bin/pip check \
 && rm -rf /tmp/wheels
USER embank
WORKDIR /data
VOLUME ["/data"]
EXPOSE 8000
# the port comes from EMBANK_PORT (serve's default too): `-e EMBANK_PORT=9000` moves both
HEALTHCHECK --interval=10s --timeout=3s --retries=3 \
  CMD python -c "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/healthz' % os.environ['EMBANK_PORT'], timeout=2)"
ENTRYPOINT ["embank"]
CMD ["serve"]
