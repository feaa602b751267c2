# One image for every singulate container (see compose.yaml). Not exercised in CI.
FROM python:3.11-slim-bookworm
RUN echo "deb http://deb.debian.org/debian bookworm-backports main" > /etc/apt/sources.list.d/backports.list \
 && apt-get update \
 && apt-get install -y --no-install-recommends -t bookworm-backports mesa-vulkan-drivers libvulkan1 \
 && apt-get install -y --no-install-recommends libgl1 libglib2.0-0 gcc g++ \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY . /app
# torch==2.13.0 from PyTorch's CPU index: PyPI's build of it brings several GB of CUDA. For a
# GPU image, drop the index (the ranker runs on the CPU either way).
RUN pip install --no-cache-dir --extra-index-url https://download.pytorch.org/whl/cpu -e .
ENV PYTHONUNBUFFERED=1
