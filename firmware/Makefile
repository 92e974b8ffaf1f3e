# The Kilobot program, built with a lab's kilolib checkout and avr-gcc:
#   make KILOLIB=/path/to/kilolib        -> build/phototaxis.hex (flash it with KiloGUI)
# KILOLIB is a kilolib checkout in which `make` has built build/kilolib.a.
KILOLIB ?= ../../kilolib
AVRCC   ?= avr-gcc
AVROC   ?= avr-objcopy
AVRSIZE ?= avr-size

# kilolib's own flags for the ATmega328P at 8 MHz
CFLAGS = -mmcu=atmega328p -DF_CPU=8000000 -Os -std=gnu99 -Wall -Wextra \
         -funsigned-char -funsigned-bitfields -fpack-struct -fshort-enums -I$(KILOLIB)
FLASH  = -R .eeprom -R .fuse -R .lock -R .signature

.PHONY: all clean
all: build/phototaxis.hex

build:
	mkdir -p $@

build/phototaxis.elf: phototaxis.c phototaxis.h $(KILOLIB)/build/kilolib.a | build
	$(AVRCC) $(CFLAGS) -o $@ phototaxis.c $(KILOLIB)/build/kilolib.a
	$(AVRSIZE) $@

build/phototaxis.hex: build/phototaxis.elf
	$(AVROC) -O ihex $(FLASH) $< $@

$(KILOLIB)/build/kilolib.a:
	@echo "no $@: set KILOLIB to a kilolib checkout and run make in it first" >&2; exit 2

clean:
	rm -rf build
