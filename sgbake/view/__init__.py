"""The browser viewer of a bake (``sgbake view``): a static WebGL2 page that draws the scene
from the engine manifest and its KTX2 files with the runtime's own GLSL (docs/viewer.md).

* :mod:`sgbake.view.page`: :func:`~sgbake.view.page.write_viewer`, the page's folder;
* :mod:`sgbake.view.geometry`: the meshes and camera the manifest leaves in the USD scene;
* :mod:`sgbake.view.serve`: the folder over HTTP on the loopback interface.
"""
