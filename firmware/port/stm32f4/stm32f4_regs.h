/* stm32f4_regs: the few STM32F405/407 registers the sync board uses (RM0090), written out here: no vendor HAL. */
#ifndef STM32F4_REGS_H
#define STM32F4_REGS_H

#include <stdint.h>

#define REG32(addr) (*(volatile uint32_t *)(addr))

/* RCC (RM0090 section 7) */
#define RCC_BASE 0x40023800u
#define RCC_CR REG32(RCC_BASE + 0x00)
#define RCC_PLLCFGR REG32(RCC_BASE + 0x04)
#define RCC_CFGR REG32(RCC_BASE + 0x08)
#define RCC_AHB1ENR REG32(RCC_BASE + 0x30)
#define RCC_APB1ENR REG32(RCC_BASE + 0x40)
#define RCC_APB2ENR REG32(RCC_BASE + 0x44)
#define RCC_CR_HSEON (1u << 16)
#define RCC_CR_HSERDY (1u << 17)
#define RCC_CR_PLLON (1u << 24)
#define RCC_CR_PLLRDY (1u << 25)
#define RCC_CFGR_SW_PLL 2u
#define RCC_CFGR_SWS_MASK (3u << 2)
#define RCC_CFGR_SWS_PLL (2u << 2)
#define RCC_AHB1ENR_GPIOAEN (1u << 0)
#define RCC_APB1ENR_TIM2EN (1u << 0)
#define RCC_APB2ENR_USART1EN (1u << 4)

/* flash interface: wait states for 168 MHz at 3.3 V */
#define FLASH_ACR REG32(0x40023C00u)

/* GPIOA */
#define GPIOA_BASE 0x40020000u
#define GPIOA_MODER REG32(GPIOA_BASE + 0x00)
#define GPIOA_OSPEEDR REG32(GPIOA_BASE + 0x08)
#define GPIOA_AFRL REG32(GPIOA_BASE + 0x20)
#define GPIOA_AFRH REG32(GPIOA_BASE + 0x24)

/* TIM2: 32-bit general-purpose timer on APB1 */
#define TIM2_BASE 0x40000000u
#define TIM2_CR1 REG32(TIM2_BASE + 0x00)
#define TIM2_DIER REG32(TIM2_BASE + 0x0C)
#define TIM2_SR REG32(TIM2_BASE + 0x10)
#define TIM2_EGR REG32(TIM2_BASE + 0x14)
#define TIM2_CCMR1 REG32(TIM2_BASE + 0x18)
#define TIM2_CCER REG32(TIM2_BASE + 0x20)
#define TIM2_CNT REG32(TIM2_BASE + 0x24)
#define TIM2_PSC REG32(TIM2_BASE + 0x28)
#define TIM2_ARR REG32(TIM2_BASE + 0x2C)
#define TIM2_CCR1 REG32(TIM2_BASE + 0x34)
#define TIM2_CCR2 REG32(TIM2_BASE + 0x38)
#define TIM_CR1_CEN (1u << 0)
#define TIM_DIER_CC1IE (1u << 1)
#define TIM_SR_CC1IF (1u << 1)
#define TIM_SR_CC1OF (1u << 9)
#define TIM_EGR_UG (1u << 0)
#define TIM_CCER_CC1E (1u << 0)
#define TIM_CCER_CC2E (1u << 4)
/* CCMR1: CC1S = 01 (input, TI1), IC1F = 0011 (8 samples at fCK_INT: glitches of < 100 ns ignored) */
#define TIM_CCMR1_CC1_INPUT_TI1 (1u << 0)
#define TIM_CCMR1_IC1F_8 (3u << 4)
/* OC2M (bits 14:12): 001 active on match, 010 inactive on match, 100 force inactive */
#define TIM_CCMR1_OC2M_SHIFT 12
#define TIM_OCM_ACTIVE_ON_MATCH 1u
#define TIM_OCM_INACTIVE_ON_MATCH 2u
#define TIM_OCM_FORCE_INACTIVE 4u

/* USART1 on APB2 */
#define USART1_BASE 0x40011000u
#define USART1_SR REG32(USART1_BASE + 0x00)
#define USART1_DR REG32(USART1_BASE + 0x04)
#define USART1_BRR REG32(USART1_BASE + 0x08)
#define USART1_CR1 REG32(USART1_BASE + 0x0C)
#define USART_SR_RXNE (1u << 5)
#define USART_SR_TXE (1u << 7)
#define USART_SR_ORE (1u << 3)
#define USART_CR1_UE (1u << 13)
#define USART_CR1_TE (1u << 3)
#define USART_CR1_RE (1u << 2)

/* NVIC */
#define NVIC_ISER0 REG32(0xE000E100u)
#define TIM2_IRQn 28

#endif
