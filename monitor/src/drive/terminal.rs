//! The terminal while driving: raw mode, the alternate screen, the cursor hidden, focus
//! reports, and the kitty keyboard protocol's press/repeat/release events where the terminal
//! has them. [`restore`] undoes all of it, once, from whichever way the program ends (drop, or
//! the panic hook).

use std::io::{self, Write};
use std::sync::atomic::{AtomicBool, Ordering};

use crossterm::cursor::{Hide, Show};
use crossterm::event::{
    DisableFocusChange, EnableFocusChange, KeyboardEnhancementFlags, PopKeyboardEnhancementFlags,
    PushKeyboardEnhancementFlags,
};
use crossterm::terminal::{
    disable_raw_mode, enable_raw_mode, supports_keyboard_enhancement, Clear, ClearType,
    EnterAlternateScreen, LeaveAlternateScreen,
};
use crossterm::{execute, queue};

/// The terminal is in raw mode (and perhaps more) and must be restored.
static ACTIVE: AtomicBool = AtomicBool::new(false);
/// Keyboard enhancement flags were pushed and must be popped.
static ENHANCED: AtomicBool = AtomicBool::new(false);

/// The terminal set up for driving; restored when dropped.
pub struct Terminal {
    /// Key release events arrive (kitty keyboard protocol).
    pub enhanced: bool,
}

impl Terminal {
    /// Raw mode, then asks the terminal whether it speaks the kitty keyboard protocol (an
    /// answer, or up to 2 s without one), then the alternate screen.
    pub fn enter() -> io::Result<Terminal> {
        enable_raw_mode()?;
        ACTIVE.store(true, Ordering::SeqCst);
        let mut term = Terminal { enhanced: false };
        let mut out = io::stdout();
        write!(
            out,
            "balanced-monitor drive: asking the terminal about key releases…\r\n"
        )?;
        out.flush()?;
        if matches!(supports_keyboard_enhancement(), Ok(true)) {
            execute!(
                out,
                PushKeyboardEnhancementFlags(
                    KeyboardEnhancementFlags::DISAMBIGUATE_ESCAPE_CODES
                        | KeyboardEnhancementFlags::REPORT_EVENT_TYPES
                        | KeyboardEnhancementFlags::REPORT_ALL_KEYS_AS_ESCAPE_CODES
                )
            )?;
            ENHANCED.store(true, Ordering::SeqCst);
            term.enhanced = true;
        }
        execute!(
            out,
            EnterAlternateScreen,
            Hide,
            EnableFocusChange,
            Clear(ClearType::All)
        )?;
        Ok(term)
    }
}

impl Drop for Terminal {
    fn drop(&mut self) {
        restore();
    }
}

/// Puts the terminal back as it was: keyboard protocol popped, focus reports off, cursor
/// shown, alternate screen left, raw mode off. Does nothing the second time, and ignores
/// errors (a hung-up terminal cannot be written).
pub fn restore() {
    if !ACTIVE.swap(false, Ordering::SeqCst) {
        return;
    }
    let mut out = io::stdout();
    if ENHANCED.swap(false, Ordering::SeqCst) {
        let _ = queue!(out, PopKeyboardEnhancementFlags);
    }
    let _ = queue!(out, DisableFocusChange, Show, LeaveAlternateScreen);
    let _ = out.flush();
    let _ = disable_raw_mode();
}
