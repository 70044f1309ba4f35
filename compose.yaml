# The design service with PostgreSQL. `docker compose up`; the one-shot `admin-token` service
# prints a new admin token to its log (docker compose logs admin-token); the service refuses
# to start without one. Two `service` replicas may share the database (jobs are claimed with
# SELECT ... FOR UPDATE SKIP LOCKED, events go over LISTEN/NOTIFY).
services:
  db:
    image: postgres:15
    environment:
      POSTGRES_USER: embank
      POSTGRES_PASSWORD: embank
      POSTGRES_DB: embank
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U embank -d embank"]
      interval: 2s
      retries: 30

  admin-token:
    build: .
    command: ["token", "create", "--role", "admin", "--site", "*", "--label", "compose"]
    environment:
      EMBANK_DATABASE_URL: postgresql+psycopg://embank:embank@db:5432/embank
    depends_on:
      db:
        condition: service_healthy
    restart: "no"

  service:
    build: .
    command: ["serve", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      EMBANK_DATABASE_URL: postgresql+psycopg://embank:embank@db:5432/embank
      # EMBANK_ROSBRIDGE_URL: ws://rosbridge:9090
      # EMBANK_ROSBRIDGE_SITE: s-curve
    ports:
      - "8000:8000"
    depends_on:
      db:
        condition: service_healthy
      admin-token:
        condition: service_completed_successfully
    restart: unless-stopped

volumes:
  pgdata:
