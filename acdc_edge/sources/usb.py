"""USB discovery of depth cameras by vendor / product id, apart from the vendor SDKs.

The SDKs list only the cameras they can open. A camera the user cannot open (no udev
rule), one on a USB 2 port, or an OAK still booting is invisible to them but not to the
bus: this module reads the bus (Linux sysfs, ``/sys/bus/usb/devices``; pyusb where
sysfs is absent and pyusb is installed) so ``acdc-edge devices`` can say what to fix.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger(__name__)

INTEL = 0x8086
MOVIDIUS = 0x03E7  # Luxonis OAK (Intel Movidius Myriad X)

#: (vendor, product) -> model name (DEVICES.md; OAK ids from depthai's udev rule).
KNOWN = {
    (INTEL, 0x0B3A): "Intel RealSense D435i",
    (INTEL, 0x0B07): "Intel RealSense D435",
    (INTEL, 0x0AD3): "Intel RealSense D415",
    (INTEL, 0x0B5C): "Intel RealSense D455",
    (MOVIDIUS, 0x2485): "Luxonis OAK (Myriad X, not booted)",
    (MOVIDIUS, 0xF63B): "Luxonis OAK (booted)",
    (MOVIDIUS, 0xF63C): "Luxonis OAK (bootloader)",
}

UDEV_HINT = {
    INTEL: "install librealsense's udev rule (99-realsense-libusb.rules into "
           "/etc/udev/rules.d, then 'sudo udevadm control --reload-rules && sudo udevadm "
           "trigger') and re-plug the camera",
    MOVIDIUS: "add the OAK udev rule: echo 'SUBSYSTEM==\"usb\", ATTRS{idVendor}==\"03e7\", "
              "MODE=\"0666\"' | sudo tee /etc/udev/rules.d/80-movidius.rules, reload the "
              "rules and re-plug the camera",
}


@dataclass(frozen=True)
class UsbCamera:
    """A depth camera on the bus. ``speed_mbps`` 480 = USB 2, >= 5000 = USB 3;
    ``accessible`` False when this user cannot open its device node."""

    vendor: int
    product: int
    model: str
    bus: int
    address: int
    speed_mbps: int | None
    serial: str
    accessible: bool | None

    @property
    def usb3(self) -> bool | None:
        return None if self.speed_mbps is None else self.speed_mbps >= 5000

    def problems(self) -> list[str]:
        """What keeps the camera from streaming 848x480 x2 + depth at 30 fps, with the fix."""
        out = []
        if self.accessible is False:
            out.append(f"no permission to open /dev/bus/usb/{self.bus:03d}/{self.address:03d}: "
                       + UDEV_HINT.get(self.vendor, "add a udev rule for it"))
        if self.usb3 is False and self.vendor == INTEL:
            out.append(f"connected at USB 2 ({self.speed_mbps} Mbit/s): use a USB 3 port and "
                       "a USB 3 cable (blue port, short cable, no passive hub)")
        return out


def _read(path: Path) -> str:
    try:
        return path.read_text().strip()
    except OSError:
        return ""


def scan_sysfs(root: str | Path = "/sys/bus/usb/devices",
               dev_root: str | Path = "/dev/bus/usb") -> list[UsbCamera] | None:
    """Known cameras under a sysfs USB tree; None when ``root`` does not exist."""
    root, dev_root = Path(root), Path(dev_root)
    if not root.is_dir():
        return None
    found = []
    for d in sorted(root.iterdir()):
        try:
            vendor, product = int(_read(d / "idVendor"), 16), int(_read(d / "idProduct"), 16)
        except ValueError:
            continue  # interfaces and hubs without ids
        model = KNOWN.get((vendor, product))
        if model is None:
            continue
        bus, address = int(_read(d / "busnum") or 0), int(_read(d / "devnum") or 0)
        speed = _read(d / "speed")
        node = dev_root / f"{bus:03d}" / f"{address:03d}"
        accessible = os.access(node, os.R_OK | os.W_OK) if node.exists() else None
        found.append(UsbCamera(vendor, product, model, bus, address,
                               int(float(speed)) if speed else None, _read(d / "serial"),
                               accessible))
    return found


def scan_pyusb() -> list[UsbCamera] | None:
    """Known cameras through pyusb; None when pyusb (or a libusb backend) is missing."""
    try:
        import usb.core
    except ImportError:
        return None
    speeds = {1: 1, 2: 12, 3: 480, 4: 5000, 5: 10000}
    try:
        devices = list(usb.core.find(find_all=True))
    except usb.core.NoBackendError:
        return None
    found = []
    for d in devices:
        model = KNOWN.get((d.idVendor, d.idProduct))
        if model is None:
            continue
        serial, accessible = "", True
        try:
            serial = d.serial_number or ""
        except (ValueError, usb.core.USBError):
            accessible = False  # reading string descriptors needs the device opened
        found.append(UsbCamera(d.idVendor, d.idProduct, model, d.bus, d.address,
                               speeds.get(d.speed), serial, accessible))
    return found


def list_usb_cameras() -> list[UsbCamera] | None:
    """The known depth cameras on the USB bus (sysfs, else pyusb); None when the bus
    cannot be read here."""
    found = scan_sysfs()
    return found if found is not None else scan_pyusb()
