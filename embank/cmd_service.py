"""`embank serve`, `embank token create` and `embank openapi`: the design service commands."""

from __future__ import annotations

import argparse
import os

from embank.schemas.roles import ROLES


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    serve = subparsers.add_parser("serve", help="run the design service (REST API)")
    serve.add_argument(
        "--db",
        dest="database_url",
        help="database URL (default: EMBANK_DATABASE_URL or sqlite:///embank.db)",
    )
    serve.add_argument(
        "--host",
        default=os.environ.get("EMBANK_HOST", "127.0.0.1"),
        help="address to listen on (default: EMBANK_HOST or 127.0.0.1)",
    )
    serve.add_argument(
        "--port",
        type=int,
        default=os.environ.get("EMBANK_PORT", "8000"),  # a string default goes through type=int
        help="TCP port (default: EMBANK_PORT or 8000)",
    )
    serve.add_argument(
        "--insecure-dev",
        action="store_true",
        help="demo only: requests without a token act as admin",
    )
    serve.add_argument(
        "--rosbridge", dest="rosbridge_url", help="rosbridge URL, e.g. ws://127.0.0.1:9090"
    )
    serve.add_argument(
        "--ros-site",
        dest="rosbridge_site",
        help="site whose maps go over ROS (it may be created later: the link takes its frames "
        "then, and again whenever its local origin changes)",
    )
    serve.add_argument(
        "--ros-version", type=int, choices=(1, 2), help="ROS 1 or ROS 2 messages (default 1)"
    )
    serve.add_argument(
        "--ros-max-message-bytes",
        type=int,
        help="largest rosbridge frame; a bigger map goes as tiles (default 8000000)",
    )
    serve.add_argument(
        "--ros-layers",
        help="GridMap layers sent, comma-separated (default desired_elevation,part,elevation,error)",
    )
    serve.add_argument(
        "--ros-decimals", type=int, help="round heights to this many decimals (default: exact)"
    )
    serve.set_defaults(func=run_serve)

    token = subparsers.add_parser("token", help="manage API tokens")
    token_sub = token.add_subparsers(dest="token_command", metavar="ACTION")
    create = token_sub.add_parser("create", help="create a token and print it once")
    create.add_argument("--role", required=True, choices=ROLES)
    create.add_argument(
        "--site", dest="sites", action="append", required=True, help="site name, or '*'; repeatable"
    )
    create.add_argument("--label", default="")
    create.add_argument("--db", dest="database_url")
    create.set_defaults(func=run_token_create)
    listing = token_sub.add_parser("list", help="list tokens (never their secrets)")
    listing.add_argument("--db", dest="database_url")
    listing.set_defaults(func=run_token_list)
    revoke = token_sub.add_parser("revoke", help="revoke a token by its id")
    revoke.add_argument("token_id", type=int, help="the id `embank token list` shows")
    revoke.add_argument("--db", dest="database_url")
    revoke.set_defaults(func=run_token_revoke)

    openapi = subparsers.add_parser(
        "openapi", help="write schemas/openapi.json and schemas/map.schema.json"
    )
    openapi.add_argument(
        "--output",
        help="path of the OpenAPI document; map.schema.json goes beside it "
        "(default: the package's schemas/openapi.json, in a checkout the repository's)",
    )
    openapi.set_defaults(func=run_openapi)


def _settings(args: argparse.Namespace, **extra):
    from pydantic import ValidationError

    from embank.cli import UsageError
    from embank.service.settings import Settings

    overrides = {k: v for k, v in extra.items() if v is not None}
    if getattr(args, "database_url", None):
        overrides["database_url"] = args.database_url
    try:
        return Settings(**overrides)
    except ValidationError as exc:
        first = exc.errors()[0]
        raise UsageError(f"setting {'.'.join(map(str, first['loc']))}: {first['msg']}") from None


def _database_error(url: str, exc: Exception):
    from embank.cli import UsageError

    return UsageError(f"cannot open the database {url!r}: {str(exc).splitlines()[0]}")


def run_serve(args: argparse.Namespace) -> int:
    from sqlalchemy.exc import ArgumentError, OperationalError

    from embank.cli import UsageError
    from embank.service.errors import StartupError
    from embank.service.http.app import create_app
    from embank.service.http.serving import exit_now, serve

    if not 0 < args.port < 65536:
        raise UsageError(f"--port must be between 1 and 65535, got {args.port}")
    settings = _settings(
        args,
        insecure_dev=True if args.insecure_dev else None,
        rosbridge_url=args.rosbridge_url,
        rosbridge_site=args.rosbridge_site,
        ros_version=args.ros_version,
        ros_max_message_bytes=args.ros_max_message_bytes,
        ros_layers=args.ros_layers,
        ros_decimals=args.ros_decimals,
    )
    if settings.insecure_dev and not _loopback(args.host):
        raise UsageError(
            f"--insecure-dev lets every request act as admin without a token, so it binds a "
            f"loopback address only (127.0.0.1, ::1, localhost), not --host {args.host}"
        )
    try:
        app = create_app(settings)
    except StartupError as exc:
        raise UsageError(str(exc)) from None
    except (ArgumentError, OperationalError) as exc:
        raise _database_error(settings.database_url, exc) from None
    # SIGTERM ends open SSE streams and long-polls at once, then exits 0 (service.http.serving).
    exit_now(serve(app, host=args.host, port=args.port))


def _loopback(host: str) -> bool:
    """Whether every address host names is a loopback one (a name is resolved)."""
    import ipaddress
    import socket

    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        found = socket.getaddrinfo(host, None, proto=socket.IPPROTO_TCP)
    except (OSError, UnicodeError):
        return False
    addresses = {info[4][0] for info in found}
    return bool(addresses) and all(ipaddress.ip_address(a).is_loopback for a in addresses)


def run_token_create(args: argparse.Namespace) -> int:
    from sqlalchemy.exc import ArgumentError, OperationalError

    from embank.cli import UsageError
    from embank.service.auth import create_token
    from embank.service.storage.db import Database

    settings = _settings(args)
    try:
        db = Database(settings.database_url)
        db.migrate()
        _, secret = create_token(db, role=args.role, sites=args.sites, label=args.label)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    except (ArgumentError, OperationalError) as exc:
        raise _database_error(settings.database_url, exc) from None
    db.dispose()
    print(secret)
    return 0


def _open_db(settings):
    from sqlalchemy.exc import ArgumentError, OperationalError

    from embank.service.storage.db import Database

    try:
        db = Database(settings.database_url)
        db.migrate()
    except (ArgumentError, OperationalError) as exc:
        raise _database_error(settings.database_url, exc) from None
    return db


def run_token_list(args: argparse.Namespace) -> int:
    """One line per token: id, role, sites, revoked or active, created, label."""
    from embank.service.auth import list_tokens

    db = _open_db(_settings(args))
    try:
        records = list_tokens(db)
    finally:
        db.dispose()
    for t in records:
        state = "revoked" if t.revoked else "active"
        created = t.created_at.strftime("%Y-%m-%dT%H:%M:%S")
        print(f"{t.id}\t{t.role}\t{','.join(t.sites)}\t{state}\t{created}\t{t.label}")
    return 0


def run_token_revoke(args: argparse.Namespace) -> int:
    from embank.cli import UsageError
    from embank.service.auth import revoke_token

    db = _open_db(_settings(args))
    try:
        record = revoke_token(db, args.token_id)
    finally:
        db.dispose()
    if record is None:
        raise UsageError(f"token {args.token_id} does not exist")
    print(f"revoked token {record.id} ({record.role}, {','.join(record.sites)})")
    return 0


def run_openapi(args: argparse.Namespace) -> int:
    from pathlib import Path

    from embank.cli import UsageError
    from embank.service.http.openapi import MAP_SCHEMA_PATH, OPENAPI_PATH, write_documents

    paths = (OPENAPI_PATH, MAP_SCHEMA_PATH)
    if args.output:
        output = Path(args.output)
        paths = (output, output.parent / MAP_SCHEMA_PATH.name)
    try:
        written = write_documents(*paths)
    except OSError as exc:  # e.g. an installed package's read-only site-packages
        folder = paths[0].parent
        raise UsageError(f"cannot write to {folder}: {exc.strerror}; give --output PATH") from None
    for path in written:
        print(path)
    return 0
