/*
 * Minimal Cortex-M4F start-up for the processor-in-the-loop image (the codegen.pil package).
 *
 * QEMU's mps2-an386 loads the ELF and starts from the vector table at 0x0: word 0 is
 * the initial stack pointer, word 1 the reset handler. The reset handler does what a
 * C runtime needs and nothing more: copy .data from its load address, zero .bss,
 * enable the FPU (the hard-float ABI passes float arguments in s0-s15, so the very
 * first float instruction would fault with the coprocessor off), open newlib's
 * semihosting handles, run main and report its return value to QEMU through exit().
 * No interrupts are enabled: SysTick is only read, never taken.
 */
#include <stdint.h>
#include <stdlib.h>

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
extern void initialise_monitor_handles(void); /* newlib librdimon: opens :tt and friends */
extern int main(void);

void Reset_Handler(void);
void Default_Handler(void);

/* Any fault ends the run with a distinct code instead of hanging until the host's timeout. */
void Default_Handler(void)
{
    exit(99);
}

__attribute__((section(".isr_vector"), used))
const void *const pil_vectors[16] = {
    &_estack,        /* initial MSP */
    Reset_Handler,   /* reset */
    Default_Handler, /* NMI */
    Default_Handler, /* HardFault */
    Default_Handler, /* MemManage */
    Default_Handler, /* BusFault */
    Default_Handler, /* UsageFault */
    0, 0, 0, 0,      /* reserved */
    Default_Handler, /* SVCall */
    Default_Handler, /* DebugMonitor */
    0,               /* reserved */
    Default_Handler, /* PendSV */
    Default_Handler, /* SysTick (never enabled as an interrupt) */
};

void Reset_Handler(void)
{
    const uint32_t *src = &_sidata;
    uint32_t *dst;
    for (dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0u;
    }
    /* CPACR: full access to CP10/CP11 (the single-precision FPU). */
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
    __asm volatile("dsb\n\tisb" ::: "memory");
    initialise_monitor_handles();
    exit(main());
}

/* newlib's __libc_init_array / __libc_fini_array call these; there are no constructors. */
void _init(void);
void _fini(void);
void _init(void) {}
void _fini(void) {}
