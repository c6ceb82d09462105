/* STM32F405RG: 1 MiB flash, 128 KiB SRAM (SRAM1 + SRAM2, contiguous); the 64 KiB CCM at
   0x1000_0000 is left unused. The same on QEMU's netduinoplus2. */
MEMORY
{
  FLASH : ORIGIN = 0x08000000, LENGTH = 1024K
  RAM   : ORIGIN = 0x20000000, LENGTH = 128K
}
