# Reproduce the paper's figures and numbers headless, into a mounted folder:
#   docker build -f docker/Dockerfile -t deformable-transport .
#   docker run --rm -v "$PWD/results:/results" deformable-transport
FROM python:3.11-slim

ENV MPLBACKEND=Agg \
    PIP_NO_CACHE_DIR=1 \
    PYTHONDONTWRITEBYTECODE=1

WORKDIR /app
COPY . /app

# The same install command as the README's first line.
RUN pip install -e .

VOLUME ["/results"]
CMD ["harness", "reproduce", "--out", "/results"]
