"""The web page to watch a site, served at `/` (owned by the web-page work)."""

from fastapi import APIRouter

router = APIRouter(include_in_schema=False)
