//! The Zenoh accounts of a race and the router's access-control list (`access_control` in
//! `server.json5`): who may send what under `pitwall/<race>/`.
//!
//! Zenoh's ACL filters messages per remote session, matched to a subject by the user name it
//! authenticated with (user/password). The list is default-deny: a message of a type and key
//! no rule allows is dropped by the router before any application sees it. Only what clients
//! send (`ingress`) is narrowed per account; what the router sends them (`egress`) is allowed
//! for the whole race, since it only ever carries what a client was allowed to ask for.
//!
//! | account | may send |
//! | --- | --- |
//! | `car-<car>` | `put` on `car/<car>/**` (commands, plans); the token `agents/<car>`; queries `info`, `standings`, `join/<car>`; subscriptions to `tick`, `events`, `standings`, `car/*/plan` |
//! | `viewer` | the same queries (less `join`) and subscriptions, and a liveliness subscription or query on `agents/*`; nothing it could publish |
//!
//! The server's own session is inside the router: no rule applies to it.

use serde_json::{json, Value};

use crate::proto::{keys, CarId, RaceId};

/// The Zenoh user name of the account that drives `car`.
pub fn car_user(car: &CarId) -> String {
    format!("car-{car}")
}

/// The Zenoh user name of the read-only account.
pub const VIEWER_USER: &str = "viewer";

/// Every message type Zenoh's ACL knows, for the egress rule.
const ALL_MESSAGES: [&str; 9] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
];

fn rule(id: &str, messages: &[&str], flow: &str, key_exprs: &[String]) -> Value {
    json!({
        "id": id,
        "messages": messages,
        "flows": [flow],
        "key_exprs": key_exprs,
        "permission": "allow",
    })
}

/// The `access_control` section for `race` and its `cars`.
pub fn access_control(race: &RaceId, cars: &[CarId]) -> Value {
    let race_all = keys::race_all(race);
    let watched =
        [keys::tick(race), keys::events(race), keys::standings(race), keys::plan_all(race)];
    let asked = [keys::info(race), keys::standings(race)];
    let mut rules = vec![
        rule("egress", &ALL_MESSAGES, "egress", &[race_all]),
        rule("watch", &["declare_subscriber"], "ingress", &watched),
        rule("ask", &["query"], "ingress", &asked),
        rule(
            "presence",
            &["declare_liveliness_subscriber", "liveliness_query"],
            "ingress",
            &[keys::agents_all(race)],
        ),
    ];
    let mut subjects = vec![json!({ "id": VIEWER_USER, "usernames": [VIEWER_USER] })];
    let mut everyone = vec![VIEWER_USER.to_owned()];
    let mut policies = Vec::new();
    for car in cars {
        let user = car_user(car);
        let own = format!("{}/**", keys::cmd(race, car).trim_end_matches("/cmd"));
        let (drive, token, join) =
            (format!("drive-{car}"), format!("token-{car}"), format!("join-{car}"));
        rules.push(rule(&drive, &["put"], "ingress", &[own]));
        rules.push(rule(&token, &["liveliness_token"], "ingress", &[keys::agent_token(race, car)]));
        rules.push(rule(&join, &["query"], "ingress", &[keys::join(race, car)]));
        subjects.push(json!({ "id": user, "usernames": [user] }));
        policies.push(json!({ "id": user, "rules": [drive, token, join], "subjects": [user] }));
        everyone.push(user);
    }
    policies.insert(
        0,
        json!({ "id": "everyone", "rules": ["egress", "watch", "ask"], "subjects": everyone }),
    );
    policies.insert(1, json!({ "id": "viewer", "rules": ["presence"], "subjects": [VIEWER_USER] }));
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_car_account_may_put_only_under_its_own_car() {
        let race = RaceId::new("r").unwrap();
        let cars = [CarId::new("a").unwrap(), CarId::new("b").unwrap()];
        let acl = access_control(&race, &cars);
        assert_eq!(acl["default_permission"], "deny");
        let rules = acl["rules"].as_array().unwrap();
        let puts: Vec<&Value> = rules
            .iter()
            .filter(|r| r["flows"] == json!(["ingress"]))
            .filter(|r| r["messages"].as_array().unwrap().iter().any(|m| m == "put"))
            .collect();
        assert_eq!(puts.len(), 2);
        assert_eq!(puts[0]["key_exprs"], json!(["pitwall/r/car/a/**"]));
        let policy = |id: &str| {
            acl["policies"].as_array().unwrap().iter().find(|p| p["id"] == id).unwrap().clone()
        };
        assert_eq!(policy("car-a")["rules"], json!(["drive-a", "token-a", "join-a"]));
        assert_eq!(policy("car-a")["subjects"], json!(["car-a"]));
        assert_eq!(policy("everyone")["subjects"], json!(["viewer", "car-a", "car-b"]));
        // The viewer's rules send nothing but subscriptions and queries.
        for id in ["watch", "ask", "presence"] {
            let r = rules.iter().find(|r| r["id"] == id).unwrap();
            for m in r["messages"].as_array().unwrap() {
                assert!(!["put", "delete", "liveliness_token", "declare_queryable", "reply"]
                    .contains(&m.as_str().unwrap()));
            }
        }
        // Zenoh accepts it.
        let text = json!({ "access_control": acl }).to_string();
        zenoh::Config::from_json5(&text).unwrap();
    }
}
