"""sgbake: Spherical Gaussian lighting, BRDF lobe sets and SSDF visibility, baked to USD.

After Iwasaki 2013, "Efficient Image-based Rendering Method using Spherical Gaussian".
The package is organised by stage of the data flow (``lighting``, ``brdf``, ``visibility``,
``scene``, ``render``), the math they share (``sg``, ``sphere``), file handling (``io``) and the
command line (``cli``).
"""

__version__ = "0.1.0"

import warnings  # noqa: E402

# numba tries TBB first when it starts its parallel threads. embreex ships an older TBB (2021.5);
# once Embree has run in the process numba finds that one, warns, and uses OpenMP, as it does
# without Embree (numba.threading_layer() is "omp" either way): the warning says nothing to users.
warnings.filterwarnings("ignore", message="The TBB threading layer requires TBB version", module=r"numba\.")

#: Version of the asset contract (docs/asset-contract.md). Every EXR header and every baked USD
#: layer records it; a change of any property name or layout bumps it.
FORMAT_VERSION = 1

from sgbake.errors import (  # noqa: E402  (re-exported for users)
    SgbakeError,
    InputError,
    UsageError,
    AssetError,
    EnvironmentError_,
)

__all__ = [
    "__version__",
    "FORMAT_VERSION",
    "SgbakeError",
    "InputError",
    "UsageError",
    "AssetError",
    "EnvironmentError_",
]
