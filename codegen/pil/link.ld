/* Linker script of the processor-in-the-loop image on QEMU mps2-an386 (the codegen.pil package).
 * Code and read-only data in SSRAM1 at 0x0 (where the core fetches its vector table),
 * data, bss, heap and stack in SSRAM2/3 at 0x20000000 (4 MB each on the AN386 model). */
MEMORY
{
    CODE (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
    RAM  (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

ENTRY(Reset_Handler)
_estack = ORIGIN(RAM) + LENGTH(RAM);

SECTIONS
{
    .text :
    {
        KEEP(*(.isr_vector))
        *(.text*)
        *(.rodata*)
        . = ALIGN(4);
    } > CODE

    .ARM.exidx : { *(.ARM.exidx*) } > CODE

    _sidata = LOADADDR(.data);
    .data :
    {
        _sdata = .;
        *(.data*)
        . = ALIGN(4);
        _edata = .;
    } > RAM AT > CODE

    .bss (NOLOAD) :
    {
        _sbss = .;
        *(.bss*)
        *(COMMON)
        . = ALIGN(8);
        _ebss = .;
    } > RAM

    /* newlib's _sbrk grows the heap from `end` towards the stack. */
    end = .;
    __end__ = .;
}
