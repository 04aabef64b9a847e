// AME C shim over libnifalcon's C++ FalconDevice, so Python can drive a Falcon with ctypes.
// Build: make (see Makefile). Loaded by services/device/backends.py (NiFalconBackend).
#include <cstdint>
#include <falcon/core/FalconDevice.h>
#include <falcon/firmware/FalconFirmwareNovintSDK.h>
#include <falcon/grip/FalconGripFourButton.h>
#include <falcon/kinematic/FalconKinematicStamper.h>

using libnifalcon::FalconDevice;

extern "C" {

// Number of Falcons on the bus, or -1 on a communication error.
int ame_falcon_count() {
    FalconDevice dev;
    int8_t count = 0;
    if (!dev.getDeviceCount(count)) return -1;
    return count;
}

// Opens Falcon `index`; loads `firmware` (may be NULL) when none is loaded yet, with up to
// `retries` attempts; homes the device. Returns an opaque handle, NULL on failure.
void* ame_falcon_open(int index, const char* firmware, int retries) {
    FalconDevice* dev = new FalconDevice;
    dev->setFalconFirmware<libnifalcon::FalconFirmwareNovintSDK>();
    dev->setFalconKinematic<libnifalcon::FalconKinematicStamper>();
    dev->setFalconGrip<libnifalcon::FalconGripFourButton>();
    if (!dev->open(static_cast<uint8_t>(index))) { delete dev; return nullptr; }
    if (!dev->isFirmwareLoaded()) {
        if (firmware == nullptr || !dev->setFirmwareFile(firmware) ||
            !dev->loadFirmware(retries, false)) {
            dev->close(); delete dev; return nullptr;
        }
    }
    dev->getFalconFirmware()->setHomingMode(true);
    return dev;
}

int ame_falcon_error(void* handle) {
    return handle ? static_cast<FalconDevice*>(handle)->getErrorCode() : -1;
}

// One I/O cycle: sets `force` (N, Falcon frame), runs the loop, writes `pos` (m) and the
// grip buttons. Returns 0 on success, the libnifalcon error code otherwise.
int ame_falcon_io(void* handle, const double* force, double* pos, unsigned* buttons) {
    FalconDevice* dev = static_cast<FalconDevice*>(handle);
    double f[3] = {force[0], force[1], force[2]};
    dev->setForce(f);
    if (!dev->runIOLoop()) return dev->getErrorCode() ? dev->getErrorCode() : 1;
    const double* p = dev->getPosition();
    pos[0] = p[0]; pos[1] = p[1]; pos[2] = p[2];
    *buttons = dev->getFalconGrip()->getDigitalInputs();
    return 0;
}

void ame_falcon_close(void* handle) {
    FalconDevice* dev = static_cast<FalconDevice*>(handle);
    if (!dev) return;
    dev->close();
    delete dev;
}

}  // extern "C"
