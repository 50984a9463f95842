/* main: the sync board on an STM32F405/407: clocks, PPS capture (TIM2 CH1, PA0), trigger out (TIM2 CH2, PA1),
   host link (USART1 PA9/PA10, 115200 8N1), all around the portable core (firmware/core/sb_board.h). */
#include "sb_board.h"
#include "stm32f4_regs.h"

#include <stdint.h>

#define HSE_HZ 8000000u
#define BAUD 115200u

static sb_board_t board;
static uint32_t timer_hz = 16000000u;   /* HSI until the PLL runs */
static uint32_t apb2_hz = 16000000u;

/* PPS captures from the interrupt to the main loop */
#define CAPTURES 8u
static volatile uint32_t capture_ring[CAPTURES];
static volatile uint32_t capture_head, capture_tail;

void TIM2_IRQHandler(void)
{
    uint32_t sr = TIM2_SR;
    if (sr & TIM_SR_CC1IF) {
        uint32_t cap = TIM2_CCR1;   /* reading CCR1 clears CC1IF */
        uint32_t h = capture_head;
        if (h - capture_tail < CAPTURES) {
            capture_ring[h % CAPTURES] = cap;
            capture_head = h + 1;
        }
    }
    TIM2_SR = ~(sr & TIM_SR_CC1OF);   /* clear an overcapture (a second edge before the first was read) */
}

/* HSE 8 MHz -> PLL 168 MHz (M 8, N 336, P 2, Q 7); APB1 42 MHz (timers 84 MHz), APB2 84 MHz. On a board
   whose crystal does not start (or an emulator without RCC) it stays on the 16 MHz HSI. */
static void clocks_init(void)
{
    RCC_CR |= RCC_CR_HSEON;
    for (uint32_t i = 0; i < 500000u && !(RCC_CR & RCC_CR_HSERDY); i++) {
    }
    if (!(RCC_CR & RCC_CR_HSERDY))
        return;
    RCC_PLLCFGR = (8u << 0) | (336u << 6) | (0u << 16) | (1u << 22) | (7u << 24);   /* PLLSRC = HSE */
    RCC_CR |= RCC_CR_PLLON;
    for (uint32_t i = 0; i < 500000u && !(RCC_CR & RCC_CR_PLLRDY); i++) {
    }
    if (!(RCC_CR & RCC_CR_PLLRDY))
        return;
    FLASH_ACR = (1u << 8) | (1u << 9) | (1u << 10) | 5u;   /* prefetch, I and D caches, 5 wait states */
    RCC_CFGR = (0u << 4) | (5u << 10) | (4u << 13) | RCC_CFGR_SW_PLL;   /* AHB /1, APB1 /4, APB2 /2 */
    for (uint32_t i = 0; i < 500000u && (RCC_CFGR & RCC_CFGR_SWS_MASK) != RCC_CFGR_SWS_PLL; i++) {
    }
    if ((RCC_CFGR & RCC_CFGR_SWS_MASK) == RCC_CFGR_SWS_PLL) {
        timer_hz = 84000000u;
        apb2_hz = 84000000u;
    }
}

static void gpio_init(void)
{
    RCC_AHB1ENR |= RCC_AHB1ENR_GPIOAEN;
    /* PA0 AF1 (TIM2_CH1, PPS in), PA1 AF1 (TIM2_CH2, trigger out), PA9/PA10 AF7 (USART1 TX/RX) */
    GPIOA_MODER = (GPIOA_MODER & ~((3u << 0) | (3u << 2) | (3u << 18) | (3u << 20))) |
                  (2u << 0) | (2u << 2) | (2u << 18) | (2u << 20);
    GPIOA_OSPEEDR |= (3u << 2);   /* trigger edge: very high speed */
    GPIOA_AFRL = (GPIOA_AFRL & ~0xFFu) | (1u << 0) | (1u << 4);
    GPIOA_AFRH = (GPIOA_AFRH & ~0xFF0u) | (7u << 4) | (7u << 8);
}

static void uart_init(void)
{
    RCC_APB2ENR |= RCC_APB2ENR_USART1EN;
    USART1_BRR = (apb2_hz + BAUD / 2) / BAUD;
    USART1_CR1 = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE;
}

static void timer_init(void)
{
    RCC_APB1ENR |= RCC_APB1ENR_TIM2EN;
    TIM2_PSC = 0;
    TIM2_ARR = 0xFFFFFFFFu;   /* free-running over all 32 bits */
    TIM2_CCMR1 = TIM_CCMR1_CC1_INPUT_TI1 | TIM_CCMR1_IC1F_8 | (TIM_OCM_FORCE_INACTIVE << TIM_CCMR1_OC2M_SHIFT);
    TIM2_CCER = TIM_CCER_CC1E | TIM_CCER_CC2E;   /* CC1 rising edge; CC2 output, active high */
    TIM2_DIER = TIM_DIER_CC1IE;
    TIM2_EGR = TIM_EGR_UG;
    TIM2_SR = 0;
    NVIC_ISER0 = 1u << TIM2_IRQn;
    TIM2_CR1 = TIM_CR1_CEN;
}

static void set_oc2(uint32_t mode, uint32_t ccr)
{
    TIM2_CCR2 = ccr;
    TIM2_CCMR1 = (TIM2_CCMR1 & ~(7u << TIM_CCMR1_OC2M_SHIFT)) | (mode << TIM_CCMR1_OC2M_SHIFT);
}

static void uart_puts(const char *s)
{
    for (; *s; s++) {
        while (!(USART1_SR & USART_SR_TXE)) {
        }
        USART1_DR = (uint8_t)*s;
    }
}

static void put_u32(char *out, uint32_t v)
{
    char tmp[11];
    int n = 0;
    do {
        tmp[n++] = (char)('0' + v % 10);
        v /= 10;
    } while (v);
    while (n)
        *out++ = tmp[--n];
    *out = 0;
}

int main(void)
{
    clocks_init();
    gpio_init();
    uart_init();
    timer_init();
    sb_board_init(&board, timer_hz);
    char line[64] = "port stm32f4, timer ";
    put_u32(line + 20, timer_hz);
    uart_puts(line);
    uart_puts(" Hz\r\n");

    int armed = 0, high = 0;
    uint32_t rise = 0, fall = 0;
    uint8_t out_byte;
    for (;;) {
        uint32_t now = TIM2_CNT;
        /* the armed trigger: the compare raises the line at rise; here we drop it at fall and report it */
        if (armed && !high && (int32_t)(now - rise) >= 0) {
            set_oc2(TIM_OCM_INACTIVE_ON_MATCH, fall);
            high = 1;
            sb_board_fired(&board);
        }
        if (armed && high && (int32_t)(now - fall) >= 0) {
            set_oc2(TIM_OCM_FORCE_INACTIVE, fall);
            armed = high = 0;
        }
        while (capture_tail != capture_head) {
            sb_board_pps(&board, capture_ring[capture_tail % CAPTURES]);
            capture_tail++;
        }
        sb_arm_t arm;
        if (!armed && sb_board_poll(&board, now, &arm)) {
            rise = arm.rise_ticks;
            fall = arm.fall_ticks;
            set_oc2(TIM_OCM_ACTIVE_ON_MATCH, rise);
            armed = 1;
        }
        if (USART1_SR & (USART_SR_RXNE | USART_SR_ORE)) {
            uint8_t b = (uint8_t)USART1_DR;
            sb_board_rx(&board, &b, 1);
        }
        if ((USART1_SR & USART_SR_TXE) && sb_board_tx(&board, &out_byte, 1) == 1)
            USART1_DR = out_byte;
    }
}
