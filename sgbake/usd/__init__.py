"""sgbake's USD layer: schema registration and the sgbake properties on prims.

Importing this package registers the schema plug-in (USD reads plug-ins when its schema registry is
first built, so this must come before the first stage opens).
"""

from sgbake.usd.schemas import SCHEMA_NAMES, register_schemas

register_schemas()

__all__ = ["SCHEMA_NAMES", "register_schemas"]
