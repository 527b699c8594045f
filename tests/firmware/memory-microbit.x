/* nRF51822 (Cortex-M0, no FPU) of the BBC micro:bit, as emulated by QEMU's microbit machine. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 256K
  RAM   : ORIGIN = 0x20000000, LENGTH = 16K
}
