/*
 * kilolib's message type, declared for builds of Kilobot programs outside a
 * kilolib checkout: the twin's host build, and the AVR syntax-and-type check.
 * The layout follows kilolib's public API (9 data bytes, a type, a CRC).
 */
#ifndef KILOBOT_MESSAGE_H
#define KILOBOT_MESSAGE_H

#include <stdint.h>

typedef struct {
    uint8_t data[9];
    uint8_t type;
    uint16_t crc;
} message_t;

/* Message types below SPECIAL reach the program; the others are kilolib's. */
typedef enum {
    NORMAL = 0,
    GPS,
    SPECIAL = 0x80,
    BOOT = 0x80,
    BOOTPGM_PAGE,
    BOOTPGM_SIZE,
    RESET,
    SLEEP,
    WAKEUP,
    CHARGE,
    VOLTAGE,
    RUN,
    READUID,
    CALIB
} message_type_t;

#endif /* KILOBOT_MESSAGE_H */
