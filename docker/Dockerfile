# co2ta service image: the API (`co2ta serve`) and the workers (`co2ta worker`) run from the same image.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    CO2TA_DATA_DIR=/data

WORKDIR /srv/co2ta
COPY pyproject.toml README.md* alembic.ini ./
COPY app ./app
COPY simcore ./simcore
COPY migrations ./migrations
# Editable install keeps migrations/ next to the package, where `co2ta migrate` finds it.
# /keys is created owned by co2ta so that a named volume mounted there starts out writable for it.
RUN pip install --no-cache-dir -e . \
    && useradd --system --home-dir /data --create-home co2ta \
    && mkdir /keys && chown co2ta /keys
USER co2ta
VOLUME ["/data", "/keys"]
EXPOSE 8000

CMD ["co2ta", "serve", "--host", "0.0.0.0", "--port", "8000"]
