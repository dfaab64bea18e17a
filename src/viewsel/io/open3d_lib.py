"""Import open3d after making sure its libusb dependency can be found.

Open3D's Linux wheels link ``libusb-1.0.so.0``, which a new machine may lack.
The ``libusb-package`` wheel ships that library; loading it with RTLD_GLOBAL
before the first ``import open3d`` satisfies the link without a system package.
"""

import ctypes
import ctypes.util
import sys

import libusb_package


def preload_libusb() -> None:
    """Make libusb-1.0 loadable for open3d (``import viewsel`` calls it, so a plain ``import open3d`` after it
    works): the system's if it has one, else libusb-package's, loaded with RTLD_GLOBAL. A dlopen, no compiler."""
    try:
        ctypes.CDLL("libusb-1.0.so.0", mode=ctypes.RTLD_GLOBAL)
        return
    except OSError:
        pass
    path = libusb_package.get_library_path()
    if path is not None:
        try:
            ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
        except OSError:
            pass


def import_open3d():
    """Return the open3d module, preloading libusb from libusb-package if the system has none (looked up once:
    ``find_library`` runs a compiler)."""
    if "open3d" in sys.modules:
        return sys.modules["open3d"]
    if ctypes.util.find_library("usb-1.0") is None:
        path = libusb_package.get_library_path()
        if path is not None:
            ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
    import open3d

    return open3d
