"""The sequential estimators' process-model kinds and the IMU-aided model's input channels."""

KIND_RESET = 0
KIND_NCR = 1
KIND_IMU = 2
KIND_NAMES = {"reset": KIND_RESET, "ncr": KIND_NCR, "imu": KIND_IMU}

# Input channels of the IMU-aided model, in this order (rad/s, m/s^2).
IMU_INPUTS = ("gx", "gy", "gz", "ax", "ay", "az")

__all__ = ["IMU_INPUTS", "KIND_IMU", "KIND_NAMES", "KIND_NCR", "KIND_RESET"]
