from __future__ import annotations

from fastapi import APIRouter

from bakefarm import __version__

from ..deps import State
from ..schemas import Health
from .common import API

router = APIRouter(prefix=API, tags=["health"])


@router.get("/health", response_model=Health)
async def health(st: State) -> Health:
    url = st.farm.engine.url
    return Health(status="ok", version=__version__, database=url.get_backend_name(), store=type(st.store).__name__,
                  schema_revision=st.revision)
