# Cross-builds the sync board image for an STM32F405/407 with Debian's gcc-arm-none-eabi; prints its size.
CORE := ../../core
BUILD ?= ../../../build/firmware-stm32f4
CC := arm-none-eabi-gcc
SIZE := arm-none-eabi-size
OBJCOPY := arm-none-eabi-objcopy
CFLAGS := -mcpu=cortex-m4 -mthumb -mfloat-abi=soft -Os -g -std=c11 -Wall -Wextra -ffunction-sections -fdata-sections \
          -ffreestanding -I$(CORE) -I.
LDFLAGS := -mcpu=cortex-m4 -mthumb -mfloat-abi=soft -T stm32f4.ld -nostartfiles --specs=nano.specs --specs=nosys.specs \
           -Wl,--gc-sections -Wl,-Map=$(BUILD)/rigsync-syncboard.map
SRCS := startup.c main.c $(CORE)/sb_crc.c $(CORE)/sb_proto.c $(CORE)/sb_clock.c $(CORE)/sb_board.c
OBJS := $(patsubst %.c,$(BUILD)/%.o,$(notdir $(SRCS)))

vpath %.c . $(CORE)

all: $(BUILD)/rigsync-syncboard.bin
	@$(SIZE) $(BUILD)/rigsync-syncboard.elf
	@echo "firmware: $(BUILD)/rigsync-syncboard.elf ($$(stat -c %s $(BUILD)/rigsync-syncboard.bin) bytes of flash image)"

$(BUILD)/%.o: %.c $(wildcard $(CORE)/*.h) stm32f4_regs.h | $(BUILD)
	$(CC) $(CFLAGS) -c $< -o $@

$(BUILD)/rigsync-syncboard.elf: $(OBJS) stm32f4.ld
	$(CC) $(LDFLAGS) $(OBJS) -o $@

$(BUILD)/rigsync-syncboard.bin: $(BUILD)/rigsync-syncboard.elf
	$(OBJCOPY) -O binary $< $@

$(BUILD):
	mkdir -p $@

clean:
	rm -rf $(BUILD)

.PHONY: all clean
